//! The capture-the-flag map: the `board.txt` text format, cell kinds and the territory
//! lists in gym-multigrid's order (ENVS.md §1.2-§1.4).
//!
//! The text has one row per line, whitespace-separated codes (`0` blue territory, `1` red
//! territory, `4` blue flag, `5` red flag, `6` obstacle); the row index is y and the column
//! index is x, because the original loads the file with `np.loadtxt(path).T`.

use std::path::Path;

use crate::Cell;

/// The map the paper's experiments use (`board.txt` of gym-multigrid's tests), embedded.
pub const BOARD_TXT: &str = include_str!("../../assets/board.txt");

/// The 12 x 12 variant with a ring of obstacles (`board_wall.txt`), embedded.
pub const BOARD_WALL_TXT: &str = include_str!("../../assets/board_wall.txt");

/// What a map cell is (`CtfWorld.OBJECT_TO_IDX`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum CellKind {
    /// Code 0.
    BlueTerritory,
    /// Code 1.
    RedTerritory,
    /// Code 4 (counts as blue territory).
    BlueFlag,
    /// Code 5 (counts as red territory).
    RedFlag,
    /// Code 6.
    Obstacle,
}

/// Bad input: a map file that cannot be used, located at its file and line.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum MapError {
    /// A token that is not one of the codes 0, 1, 4, 5, 6.
    #[error(
        "{file}:{line}:{column}: `{token}` is not a map code (0 blue territory, 1 red territory, 4 blue flag, 5 red flag, 6 obstacle){hint}"
    )]
    BadCode {
        /// The file (or `<string>`).
        file: String,
        /// 1-based line.
        line: usize,
        /// 1-based column of the token, in characters.
        column: usize,
        /// The token.
        token: String,
        /// Extra advice for codes 2 and 3.
        hint: &'static str,
    },
    /// A row with a different number of cells than the first row.
    #[error("{file}:{line}: ragged row: {found} cells, but the first row (line {first_line}) has {expected}")]
    RaggedRow {
        /// The file.
        file: String,
        /// 1-based line of the offending row.
        line: usize,
        /// Cells on that row.
        found: usize,
        /// Cells on the first row.
        expected: usize,
        /// Line of the first row.
        first_line: usize,
    },
    /// A missing flag.
    #[error("{file}: the map has no {team} flag (code {code})")]
    NoFlag {
        /// The file.
        file: String,
        /// `blue` or `red`.
        team: &'static str,
        /// The flag's code.
        code: u8,
    },
    /// More than one flag of a team (the original silently uses the first one).
    #[error("{file}:{line}: a second {team} flag (code {code}); the first is on line {first_line}")]
    SecondFlag {
        /// The file.
        file: String,
        /// Line of the second flag.
        line: usize,
        /// `blue` or `red`.
        team: &'static str,
        /// The flag's code.
        code: u8,
        /// Line of the first flag.
        first_line: usize,
    },
    /// No rows at all.
    #[error("{file}: the map is empty")]
    Empty {
        /// The file.
        file: String,
    },
    /// The file cannot be read.
    #[error("{file}: cannot read the map: {reason}")]
    Io {
        /// The file.
        file: String,
        /// The operating system's reason.
        reason: String,
    },
}

/// A parsed map with its derived, order-sensitive lists.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct CtfMap {
    width: i32,
    height: i32,
    kinds: Vec<CellKind>,
    /// Blue territory cells in `np.where` order (x, then y), the blue flag appended last.
    pub blue_territory: Vec<Cell>,
    /// Red territory cells in `np.where` order, the red flag appended last.
    pub red_territory: Vec<Cell>,
    /// Obstacle cells in `np.where` order.
    pub obstacles: Vec<Cell>,
    /// The blue flag.
    pub blue_flag: Cell,
    /// The red flag.
    pub red_flag: Cell,
}

impl CtfMap {
    /// The embedded `board.txt`.
    pub fn board() -> CtfMap {
        CtfMap::parse(BOARD_TXT, "board.txt").expect("the embedded board.txt is a valid map")
    }

    /// Reads and parses a map file.
    pub fn load(path: &Path) -> Result<CtfMap, MapError> {
        let file = path.display().to_string();
        let text =
            std::fs::read_to_string(path).map_err(|e| MapError::Io { file: file.clone(), reason: e.to_string() })?;
        CtfMap::parse(&text, &file)
    }

    /// Parses map text; `file` names the source in error messages. Blank lines and `#`
    /// comments are skipped, as `np.loadtxt` does.
    pub fn parse(text: &str, file: &str) -> Result<CtfMap, MapError> {
        let rows = parse_rows(text, file)?;
        let Some((first_line, first)) = rows.first() else {
            return Err(MapError::Empty { file: file.to_string() });
        };
        for (line, row) in &rows {
            if row.len() != first.len() {
                return Err(MapError::RaggedRow {
                    file: file.to_string(),
                    line: *line,
                    found: row.len(),
                    expected: first.len(),
                    first_line: *first_line,
                });
            }
        }
        let width = first.len() as i32;
        let height = rows.len() as i32;
        let mut kinds = Vec::with_capacity((width * height) as usize);
        let mut flags: [Option<(Cell, usize)>; 2] = [None, None];
        for (y, (line, row)) in rows.iter().enumerate() {
            for (x, &kind) in row.iter().enumerate() {
                kinds.push(kind);
                let team = match kind {
                    CellKind::BlueFlag => 0,
                    CellKind::RedFlag => 1,
                    _ => continue,
                };
                if let Some((_, first_line)) = flags[team] {
                    return Err(MapError::SecondFlag {
                        file: file.to_string(),
                        line: *line,
                        team: ["blue", "red"][team],
                        code: [4, 5][team],
                        first_line,
                    });
                }
                flags[team] = Some((Cell::new(x as i32, y as i32), *line));
            }
        }
        let flag = |team: usize| {
            flags[team].map(|(c, _)| c).ok_or(MapError::NoFlag {
                file: file.to_string(),
                team: ["blue", "red"][team],
                code: [4, 5][team],
            })
        };
        let (blue_flag, red_flag) = (flag(0)?, flag(1)?);
        let mut map = CtfMap {
            width,
            height,
            kinds,
            blue_territory: Vec::new(),
            red_territory: Vec::new(),
            obstacles: Vec::new(),
            blue_flag,
            red_flag,
        };
        map.blue_territory = map.cells_of(CellKind::BlueTerritory);
        map.blue_territory.push(blue_flag);
        map.red_territory = map.cells_of(CellKind::RedTerritory);
        map.red_territory.push(red_flag);
        map.obstacles = map.cells_of(CellKind::Obstacle);
        Ok(map)
    }

    /// Number of columns (the x extent).
    pub fn width(&self) -> i32 {
        self.width
    }

    /// Number of rows (the y extent).
    pub fn height(&self) -> i32 {
        self.height
    }

    /// Number of cells.
    pub fn n_cells(&self) -> usize {
        self.kinds.len()
    }

    /// Whether `cell` lies on the map.
    #[inline]
    pub fn contains(&self, cell: Cell) -> bool {
        cell.x >= 0 && cell.y >= 0 && cell.x < self.width && cell.y < self.height
    }

    /// The dense index of an on-map cell (row-major in y).
    #[inline]
    pub fn index(&self, cell: Cell) -> usize {
        (cell.y * self.width + cell.x) as usize
    }

    /// The cell of a dense index.
    #[inline]
    pub fn cell(&self, index: usize) -> Cell {
        Cell::new(index as i32 % self.width, index as i32 / self.width)
    }

    /// The kind of an on-map cell.
    #[inline]
    pub fn kind(&self, cell: Cell) -> CellKind {
        self.kinds[self.index(cell)]
    }

    /// All cells of exactly `kind`, in `np.where` order on the transposed map (x, then y).
    pub fn cells_of(&self, kind: CellKind) -> Vec<Cell> {
        let mut out = Vec::new();
        for x in 0..self.width {
            for y in 0..self.height {
                let c = Cell::new(x, y);
                if self.kind(c) == kind {
                    out.push(c);
                }
            }
        }
        out
    }
}

fn parse_rows(text: &str, file: &str) -> Result<Vec<(usize, Vec<CellKind>)>, MapError> {
    let mut rows = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line = raw.split('#').next().unwrap_or("");
        if line.trim().is_empty() {
            continue;
        }
        let mut row = Vec::new();
        for (start, token) in tokens(line) {
            let code = token.parse::<f64>().ok().filter(|v| v.fract() == 0.0);
            let kind = match code.map(|v| v as i64) {
                Some(0) => CellKind::BlueTerritory,
                Some(1) => CellKind::RedTerritory,
                Some(4) => CellKind::BlueFlag,
                Some(5) => CellKind::RedFlag,
                Some(6) => CellKind::Obstacle,
                other => {
                    let hint = if matches!(other, Some(2 | 3)) {
                        "; codes 2 and 3 are agents, which the environment spawns itself"
                    } else {
                        ""
                    };
                    return Err(MapError::BadCode {
                        file: file.to_string(),
                        line: i + 1,
                        column: line[..start].chars().count() + 1,
                        token: token.to_string(),
                        hint,
                    });
                }
            };
            row.push(kind);
        }
        rows.push((i + 1, row));
    }
    Ok(rows)
}

/// Whitespace-separated tokens with their byte offsets.
fn tokens(line: &str) -> impl Iterator<Item = (usize, &str)> {
    line.split_whitespace().map(move |t| (t.as_ptr() as usize - line.as_ptr() as usize, t))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cells(v: &[(i32, i32)]) -> Vec<Cell> {
        v.iter().map(|&(x, y)| Cell::new(x, y)).collect()
    }

    #[test]
    fn board_lists_follow_np_where_order() {
        let m = CtfMap::board();
        assert_eq!((m.width(), m.height()), (10, 10));
        assert_eq!(m.blue_flag, Cell::new(9, 4));
        assert_eq!(m.red_flag, Cell::new(1, 6));
        assert_eq!(m.obstacles, cells(&[(4, 4), (4, 5), (5, 4), (5, 5)]));
        assert_eq!(m.blue_territory.len(), 48);
        assert_eq!(m.red_territory.len(), 48);
        assert_eq!(&m.blue_territory[..5], &cells(&[(5, 0), (5, 1), (5, 2), (5, 3), (5, 6)])[..]);
        assert_eq!(&m.blue_territory[43..], &cells(&[(9, 6), (9, 7), (9, 8), (9, 9), (9, 4)])[..]);
        assert_eq!(&m.red_territory[10..16], &cells(&[(1, 0), (1, 1), (1, 2), (1, 3), (1, 4), (1, 5)])[..]);
        assert_eq!(*m.red_territory.last().unwrap(), Cell::new(1, 6));
    }

    #[test]
    fn board_wall_has_the_documented_counts() {
        let m = CtfMap::parse(BOARD_WALL_TXT, "board_wall.txt").unwrap();
        assert_eq!(m.obstacles.len(), 52);
        assert_eq!(m.blue_flag, Cell::new(10, 5));
        assert_eq!(m.red_flag, Cell::new(2, 7));
        assert_eq!((m.blue_territory.len(), m.red_territory.len()), (46, 46));
    }

    #[test]
    fn map_errors_name_file_line_and_column() {
        let e = CtfMap::parse("0 1 4\n0 x 5\n", "m.txt").unwrap_err();
        assert_eq!(
            e.to_string(),
            "m.txt:2:3: `x` is not a map code (0 blue territory, 1 red territory, 4 blue flag, 5 red flag, 6 obstacle)"
        );
        let e = CtfMap::parse("0 1 4\n0 3 5\n", "m.txt").unwrap_err();
        assert!(e.to_string().contains("codes 2 and 3 are agents"), "{e}");
        let e = CtfMap::parse("0 1 4\n\n0 5\n", "m.txt").unwrap_err();
        assert_eq!(e.to_string(), "m.txt:3: ragged row: 2 cells, but the first row (line 1) has 3");
        let e = CtfMap::parse("0 1 4\n0 1 1\n", "m.txt").unwrap_err();
        assert_eq!(e.to_string(), "m.txt: the map has no red flag (code 5)");
        let e = CtfMap::parse("0 4 5\n0 4 1\n", "m.txt").unwrap_err();
        assert_eq!(e.to_string(), "m.txt:2: a second blue flag (code 4); the first is on line 1");
        let e = CtfMap::parse("# nothing\n\n", "m.txt").unwrap_err();
        assert_eq!(e.to_string(), "m.txt: the map is empty");
        let e = CtfMap::load(Path::new("/nonexistent/map.txt")).unwrap_err();
        assert!(e.to_string().starts_with("/nonexistent/map.txt: cannot read the map"), "{e}");
    }

    #[test]
    fn float_codes_are_accepted_like_loadtxt() {
        let m = CtfMap::parse("0.0 1 4\n0 1.0 5\n", "m.txt").unwrap();
        assert_eq!(m.red_flag, Cell::new(2, 1));
    }
}
