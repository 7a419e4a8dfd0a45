//! The red team's scripted policies (ENVS.md §1.13): random walk, and the destination
//! policies patrol, patrol-fight, fight and capture, which step along the A* path toward a
//! target with probability `p_optimal` and act uniformly at random otherwise.

use std::fmt;
use std::str::FromStr;

use crate::Cell;
use crate::draw::{ChoiceItems, DrawSource};

use super::Action;
use super::astar::{FirstStepTable, wheel_first_step};
use super::map::{CellKind, CtfMap};

/// The enemy policy names, as the CLI and the configuration spell them.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum EnemyKind {
    /// `RwPolicy`: a uniform action among the 5, ignoring the state.
    RandomWalk,
    /// `PatrolPolicy`: guard the border cells next to the own territory.
    Patrol,
    /// `PatrolFightPolicy`: patrol, but chase the closest blue agent while any blue agent
    /// is in red territory.
    PatrolFight,
    /// `FightPolicy`: chase the closest blue agent.
    Fight,
    /// `CapturePolicy`: head for the blue flag.
    Capture,
}

impl EnemyKind {
    /// Every policy, in documentation order.
    pub const ALL: [EnemyKind; 5] =
        [EnemyKind::RandomWalk, EnemyKind::Patrol, EnemyKind::PatrolFight, EnemyKind::Fight, EnemyKind::Capture];

    /// The kebab-case name.
    pub fn name(self) -> &'static str {
        match self {
            EnemyKind::RandomWalk => "random-walk",
            EnemyKind::Patrol => "patrol",
            EnemyKind::PatrolFight => "patrol-fight",
            EnemyKind::Fight => "fight",
            EnemyKind::Capture => "capture",
        }
    }
}

impl fmt::Display for EnemyKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Bad input: an enemy policy name that does not exist.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown enemy policy `{0}`; valid names: random-walk, patrol, patrol-fight, fight, capture")]
pub struct UnknownEnemy(pub String);

impl FromStr for EnemyKind {
    type Err = UnknownEnemy;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        EnemyKind::ALL.into_iter().find(|k| k.name() == s).ok_or_else(|| UnknownEnemy(s.to_string()))
    }
}

/// How the destination policies find their first step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum AStarMode {
    /// The wheel's A*, which ignores obstacles (closed form).
    Wheel,
    /// The dev branch's A*, which walks around obstacles (literal port, tables cached).
    ObstacleAware,
}

/// What a red policy sees: the pre-move state of the step (the "positional" observation).
pub struct EnemyView<'a> {
    /// Blue agents' cells, alive or dead.
    pub blue: &'a [Cell],
    /// Which blue agents are defeated.
    pub blue_dead: &'a [bool],
}

/// The red team's policy with everything it precomputes from the map.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct Enemy {
    kind: EnemyKind,
    p_optimal: f64,
    astar: AStarMode,
    target_dead_agents: bool,
    /// The patrol border (ENVS.md §1.13 `locate_border`), duplicates kept.
    border: Vec<Cell>,
    /// The multiset of border cells next to a border cell, the target draw's candidates.
    border_candidates: Vec<Cell>,
    dev_table: Option<FirstStepTable>,
}

impl Enemy {
    /// Builds the policy for the red team on `map`.
    pub fn new(kind: EnemyKind, map: &CtfMap, p_optimal: f64, astar: AStarMode, target_dead_agents: bool) -> Self {
        let border = red_border(map);
        let border_candidates = border_candidates(&border);
        let dev_table = (astar == AStarMode::ObstacleAware).then(|| FirstStepTable::new(map));
        Enemy { kind, p_optimal, astar, target_dead_agents, border, border_candidates, dev_table }
    }

    /// The policy's kind.
    pub fn kind(&self) -> EnemyKind {
        self.kind
    }

    /// The red patrol border.
    pub fn border(&self) -> &[Cell] {
        &self.border
    }

    /// The candidates of the patrol's random target draw.
    pub fn border_candidates(&self) -> &[Cell] {
        &self.border_candidates
    }

    /// One red agent's action at `pos`, drawing from `draws` in the original's order:
    /// the target draw (patrol on the border), the optimal-or-random draw, the random action.
    pub fn act(&mut self, map: &CtfMap, view: &EnemyView<'_>, pos: Cell, draws: &mut impl DrawSource) -> Action {
        if self.kind == EnemyKind::RandomWalk {
            return random_action(draws);
        }
        let target = self.target(map, view, pos, draws);
        let next = match (&mut self.dev_table, self.astar) {
            (Some(table), AStarMode::ObstacleAware) => table.dev_first_step(map, pos, target),
            _ => wheel_first_step(pos, target),
        };
        let optimal = draws.choice_p(ChoiceItems::Bools, &[self.p_optimal, 1.0 - self.p_optimal]) == 0;
        if optimal { Action::toward(pos, next) } else { random_action(draws) }
    }

    /// `get_target` of the destination policies (random walk has none: its own cell).
    pub fn target(&self, map: &CtfMap, view: &EnemyView<'_>, pos: Cell, draws: &mut impl DrawSource) -> Cell {
        match self.kind {
            EnemyKind::RandomWalk => pos,
            EnemyKind::Capture => map.blue_flag,
            EnemyKind::Fight => self.closest_blue(view, pos),
            EnemyKind::Patrol => self.patrol_target(pos, draws),
            EnemyKind::PatrolFight => {
                let intruder = view
                    .blue
                    .iter()
                    .zip(view.blue_dead)
                    .any(|(c, dead)| (self.target_dead_agents || !dead) && in_red_territory(map, *c));
                if intruder { self.closest_blue(view, pos) } else { self.patrol_target(pos, draws) }
            }
        }
    }

    fn patrol_target(&self, pos: Cell, draws: &mut impl DrawSource) -> Cell {
        if self.border.contains(&pos) {
            if self.border_candidates.is_empty() {
                // numpy raises on an empty choice; this port keeps the agent where it is.
                return pos;
            }
            self.border_candidates[draws.choice(ChoiceItems::Cells(&self.border_candidates))]
        } else {
            closest(pos, &self.border).unwrap_or(pos)
        }
    }

    fn closest_blue(&self, view: &EnemyView<'_>, pos: Cell) -> Cell {
        let mut best: Option<(i32, Cell)> = None;
        for (c, dead) in view.blue.iter().zip(view.blue_dead) {
            if *dead && !self.target_dead_agents {
                continue;
            }
            let d = pos.dist2(*c);
            if best.is_none_or(|(bd, _)| d < bd) {
                best = Some((d, *c));
            }
        }
        best.map_or(pos, |(_, c)| c)
    }
}

fn random_action(draws: &mut impl DrawSource) -> Action {
    Action::from_index(draws.integers(0, 5) as usize).expect("integers(0, 5) is a valid action")
}

fn in_red_territory(map: &CtfMap, c: Cell) -> bool {
    map.contains(c) && matches!(map.kind(c), CellKind::RedTerritory | CellKind::RedFlag)
}

/// `closest_area_pos`: the first cell of `area` at the smallest Euclidean distance.
pub fn closest(pos: Cell, area: &[Cell]) -> Option<Cell> {
    let mut best: Option<(i32, Cell)> = None;
    for c in area {
        let d = pos.dist2(*c);
        if best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, *c));
        }
    }
    best.map(|(_, c)| c)
}

const DIRECTIONS: [(i32, i32); 4] = [(0, 1), (0, -1), (1, 0), (-1, 0)];

/// `locate_border` for the red team: for each red territory cell (flag excluded), the first
/// neighbor in direction order that is a blue territory cell (flag excluded) or an obstacle.
pub fn red_border(map: &CtfMap) -> Vec<Cell> {
    let mut border = Vec::new();
    for loc in map.cells_of(CellKind::RedTerritory) {
        for (dx, dy) in DIRECTIONS {
            let n = Cell::new(loc.x + dx, loc.y + dy);
            if map.contains(n) && matches!(map.kind(n), CellKind::BlueTerritory | CellKind::Obstacle) {
                border.push(n);
                break;
            }
        }
    }
    border
}

/// The patrol's target candidates: `p + d` for every border entry `p` and direction `d`
/// (in that order) that is itself a border cell.
pub fn border_candidates(border: &[Cell]) -> Vec<Cell> {
    let mut out = Vec::new();
    for p in border {
        for (dx, dy) in DIRECTIONS {
            let n = Cell::new(p.x + dx, p.y + dy);
            if border.contains(&n) {
                out.push(n);
            }
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cells(v: &[(i32, i32)]) -> Vec<Cell> {
        v.iter().map(|&(x, y)| Cell::new(x, y)).collect()
    }

    #[test]
    fn red_border_on_board_matches_the_spec() {
        let map = CtfMap::board();
        let border = red_border(&map);
        assert_eq!(border, cells(&[(4, 4), (4, 5), (5, 0), (5, 1), (5, 2), (4, 4), (4, 5), (5, 7), (5, 8), (5, 9)]));
        let mut cand = border_candidates(&border);
        assert_eq!(cand.len(), 12);
        cand.sort_by_key(|c| (c.x, c.y));
        let expect =
            cells(&[(4, 4), (4, 4), (4, 5), (4, 5), (5, 0), (5, 1), (5, 1), (5, 2), (5, 7), (5, 8), (5, 8), (5, 9)]);
        assert_eq!(cand, expect);
    }

    #[test]
    fn enemy_names_round_trip_and_unknown_lists_valid_ones() {
        for k in EnemyKind::ALL {
            assert_eq!(k.name().parse::<EnemyKind>(), Ok(k));
        }
        let e = "roomba".parse::<EnemyKind>().unwrap_err();
        assert_eq!(
            e.to_string(),
            "unknown enemy policy `roomba`; valid names: random-walk, patrol, patrol-fight, fight, capture"
        );
    }
}
