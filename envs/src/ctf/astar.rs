//! The enemy's A* first step (ENVS.md §1.13).
//!
//! The wheel's A* ignores obstacles, so its first step has a closed form ([`wheel_first_step`]).
//! The dev branch's A* avoids obstacles and breaks ties by comparing its heap entries as
//! Python tuples `(f, g, h, parent, loc)`, parent chains included; [`python_a_star`] is a
//! literal port of that search (Python's `heapq` included), so the ties come out the same.

use crate::Cell;

use super::map::{CellKind, CtfMap};

/// The first step of the wheel's A* from `from` toward `to`: the lexicographically smallest
/// `(x, y)` neighbor on a Manhattan-shortest path, or `from` itself when already there.
#[inline]
pub fn wheel_first_step(from: Cell, to: Cell) -> Cell {
    if to.x < from.x {
        Cell::new(from.x - 1, from.y)
    } else if to.y < from.y {
        Cell::new(from.x, from.y - 1)
    } else if to.y > from.y {
        Cell::new(from.x, from.y + 1)
    } else if to.x > from.x {
        Cell::new(from.x + 1, from.y)
    } else {
        from
    }
}

/// Which cells the search may enter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Blocking {
    /// The wheel: nothing is blocked (it only refuses map value 8, which never occurs).
    Nothing,
    /// Dev 7458ebc: obstacles are blocked, except the target cell itself.
    ObstaclesExceptTarget,
}

#[derive(Clone, Copy)]
struct Node {
    f: i32,
    g: i32,
    h: i32,
    parent: Option<usize>,
    loc: Cell,
}

/// A literal port of `gym_multigrid.policy.ctf.utils.a_star`: returns the path from `start`
/// to `end` (both included), or an empty path when `end` cannot be reached.
pub fn python_a_star(map: &CtfMap, start: Cell, end: Cell, blocking: Blocking) -> Vec<Cell> {
    let mut arena: Vec<Node> = Vec::new();
    let h0 = manhattan(start, end);
    arena.push(Node { f: h0, g: 0, h: h0, parent: None, loc: start });
    let mut open: Vec<usize> = vec![0];
    let mut closed: Vec<usize> = Vec::new();
    while !open.is_empty() {
        let current = heappop(&arena, &mut open);
        closed.push(current);
        let cur = arena[current];
        if cur.loc == end {
            return path_to(&arena, current);
        }
        for (dx, dy) in [(0, 1), (0, -1), (1, 0), (-1, 0)] {
            let loc = Cell::new(cur.loc.x + dx, cur.loc.y + dy);
            if !map.contains(loc) || blocked(map, loc, end, blocking) {
                continue;
            }
            let g = cur.g + 1;
            let h = manhattan(loc, end);
            let f = g + h;
            let node = Node { f, g, h, parent: Some(current), loc };
            if let Some(ci) = closed.iter().position(|&n| arena[n].loc == loc) {
                if f < arena[closed[ci]].f {
                    closed.remove(ci);
                    arena.push(node);
                    heappush(&arena, &mut open, arena.len() - 1);
                }
            } else if let Some(oi) = open.iter().position(|&n| arena[n].loc == loc) {
                if f < arena[open[oi]].f {
                    open.remove(oi);
                    arena.push(node);
                    open.push(arena.len() - 1);
                    heapify(&arena, &mut open);
                }
            } else {
                arena.push(node);
                heappush(&arena, &mut open, arena.len() - 1);
            }
        }
    }
    Vec::new()
}

fn blocked(map: &CtfMap, loc: Cell, end: Cell, blocking: Blocking) -> bool {
    match blocking {
        Blocking::Nothing => false,
        Blocking::ObstaclesExceptTarget => loc != end && map.kind(loc) == CellKind::Obstacle,
    }
}

fn manhattan(a: Cell, b: Cell) -> i32 {
    (a.x - b.x).abs() + (a.y - b.y).abs()
}

fn path_to(arena: &[Node], mut node: usize) -> Vec<Cell> {
    let mut path = vec![arena[node].loc];
    while let Some(p) = arena[node].parent {
        path.push(arena[p].loc);
        node = p;
    }
    path.reverse();
    path
}

/// Python's tuple order on `(f, g, h, parent, loc)`: parents compare recursively, and
/// `None` only ever meets `None` (only the start node has no parent, and it has g = 0).
fn less(arena: &[Node], a: usize, b: usize) -> bool {
    cmp(arena, a, b) == std::cmp::Ordering::Less
}

fn cmp(arena: &[Node], a: usize, b: usize) -> std::cmp::Ordering {
    if a == b {
        return std::cmp::Ordering::Equal;
    }
    let (na, nb) = (arena[a], arena[b]);
    (na.f, na.g, na.h)
        .cmp(&(nb.f, nb.g, nb.h))
        .then_with(|| match (na.parent, nb.parent) {
            (Some(pa), Some(pb)) => cmp(arena, pa, pb),
            (None, None) => std::cmp::Ordering::Equal,
            (None, Some(_)) => std::cmp::Ordering::Less,
            (Some(_), None) => std::cmp::Ordering::Greater,
        })
        .then_with(|| (na.loc.x, na.loc.y).cmp(&(nb.loc.x, nb.loc.y)))
}

// heapq's `_siftdown`, `_siftup`, `heappush`, `heappop` and `heapify`, verbatim.

fn siftdown(arena: &[Node], heap: &mut [usize], startpos: usize, mut pos: usize) {
    let newitem = heap[pos];
    while pos > startpos {
        let parentpos = (pos - 1) >> 1;
        let parent = heap[parentpos];
        if less(arena, newitem, parent) {
            heap[pos] = parent;
            pos = parentpos;
            continue;
        }
        break;
    }
    heap[pos] = newitem;
}

fn siftup(arena: &[Node], heap: &mut [usize], mut pos: usize) {
    let endpos = heap.len();
    let startpos = pos;
    let newitem = heap[pos];
    let mut childpos = 2 * pos + 1;
    while childpos < endpos {
        let rightpos = childpos + 1;
        if rightpos < endpos && !less(arena, heap[childpos], heap[rightpos]) {
            childpos = rightpos;
        }
        heap[pos] = heap[childpos];
        pos = childpos;
        childpos = 2 * pos + 1;
    }
    heap[pos] = newitem;
    siftdown(arena, heap, startpos, pos);
}

fn heappush(arena: &[Node], heap: &mut Vec<usize>, item: usize) {
    heap.push(item);
    let last = heap.len() - 1;
    siftdown(arena, heap, 0, last);
}

fn heappop(arena: &[Node], heap: &mut Vec<usize>) -> usize {
    let last = heap.pop().expect("heappop on a non-empty heap");
    if heap.is_empty() {
        return last;
    }
    let top = std::mem::replace(&mut heap[0], last);
    siftup(arena, heap, 0);
    top
}

fn heapify(arena: &[Node], heap: &mut [usize]) {
    for i in (0..heap.len() / 2).rev() {
        siftup(arena, heap, i);
    }
}

/// A first-step table for every (start, target) pair of a map, computed lazily.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct FirstStepTable {
    n_cells: usize,
    // 0 = not computed yet; otherwise 1 + the index of the step cell.
    steps: Vec<u32>,
}

impl FirstStepTable {
    /// An empty table for `map`.
    pub fn new(map: &CtfMap) -> Self {
        let n = map.n_cells();
        FirstStepTable { n_cells: n, steps: vec![0; n * n] }
    }

    /// The dev A*'s first step from `from` to `to`; `from` when no path exists (the dev
    /// code raises an exception there; staying put is this port's documented choice).
    pub fn dev_first_step(&mut self, map: &CtfMap, from: Cell, to: Cell) -> Cell {
        let slot = map.index(from) * self.n_cells + map.index(to);
        if self.steps[slot] == 0 {
            let path = python_a_star(map, from, to, Blocking::ObstaclesExceptTarget);
            let step = match path.as_slice() {
                [] => from,
                [_] => to,
                [_, next, ..] => *next,
            };
            self.steps[slot] = map.index(step) as u32 + 1;
        }
        map.cell(self.steps[slot] as usize - 1)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn literal_port_without_blocking_equals_the_closed_form() {
        let map = CtfMap::board();
        for a in 0..map.n_cells() {
            for b in 0..map.n_cells() {
                let (from, to) = (map.cell(a), map.cell(b));
                let path = python_a_star(&map, from, to, Blocking::Nothing);
                let step = if path.len() > 1 { path[1] } else { to };
                assert_eq!(step, wheel_first_step(from, to), "{from:?} -> {to:?}");
                assert_eq!(path.len() as i32, manhattan(from, to) + 1);
            }
        }
    }

    #[test]
    fn dev_search_walks_around_the_obstacle_block() {
        let map = CtfMap::board();
        let path = python_a_star(&map, Cell::new(3, 4), Cell::new(6, 4), Blocking::ObstaclesExceptTarget);
        assert_eq!(path.len(), 6);
        assert!(path.iter().all(|c| map.kind(*c) != CellKind::Obstacle));
    }
}
