//! The enemy's A* first step for every (start, target) pair of `board.txt`, against the
//! recorded tables of the wheel (`astar_first_step_pypi.json`) and of dev 7458ebc
//! (`astar_first_step_dev.json`), which also gives each path's length.

use std::path::PathBuf;

use s2act_envs::Cell;
use s2act_envs::ctf::astar::{Blocking, FirstStepTable, python_a_star, wheel_first_step};
use s2act_envs::ctf::map::CtfMap;
use serde_json::Value;

fn table(name: &str) -> Value {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = root.join("reference");
    serde_json::from_str(&std::fs::read_to_string(dir.join("ctf").join(name)).unwrap()).unwrap()
}

fn cell(v: &Value) -> Cell {
    Cell::new(v[0].as_i64().unwrap() as i32, v[1].as_i64().unwrap() as i32)
}

fn pairs(map: &CtfMap) -> impl Iterator<Item = (Cell, Cell, String)> + '_ {
    (0..map.n_cells()).flat_map(move |a| {
        (0..map.n_cells()).map(move |b| {
            let (s, t) = (map.cell(a), map.cell(b));
            (s, t, format!("{},{}->{},{}", s.x, s.y, t.x, t.y))
        })
    })
}

#[test]
fn wheel_first_step_matches_the_pypi_table_for_every_pair() {
    let map = CtfMap::board();
    let t = table("astar_first_step_pypi.json");
    let mut n = 0;
    for (s, g, key) in pairs(&map) {
        assert_eq!(wheel_first_step(s, g), cell(&t["first_step"][&key]), "{key}");
        let path = python_a_star(&map, s, g, Blocking::Nothing);
        assert_eq!(path.len() as u64, t["path_len"][&key].as_u64().unwrap(), "{key}: path length");
        n += 1;
    }
    assert_eq!(n, 10_000);
}

#[test]
fn dev_first_step_matches_the_dev_table_for_every_pair() {
    let map = CtfMap::board();
    let t = table("astar_first_step_dev.json");
    let mut cache = FirstStepTable::new(&map);
    let (mut n, mut differ_from_wheel) = (0, 0);
    for (s, g, key) in pairs(&map) {
        let expect = cell(&t["first_step"][&key]);
        assert_eq!(cache.dev_first_step(&map, s, g), expect, "{key}");
        let path = python_a_star(&map, s, g, Blocking::ObstaclesExceptTarget);
        assert_eq!(path.len() as u64, t["path_len"][&key].as_u64().unwrap(), "{key}: path length");
        differ_from_wheel += usize::from(expect != wheel_first_step(s, g));
        n += 1;
    }
    assert_eq!((n, differ_from_wheel), (10_000, 612));
}
