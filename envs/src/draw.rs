//! Injectable sources of random draws (ENVS.md §1.15).
//!
//! Every random call the Python originals make has a method on [`DrawSource`], with the same
//! arguments, so an environment can run either on a seeded generator ([`SeededDraws`], the
//! product) or on the recorded draws of a Python trace ([`ReplayDraws`], the replay tests),
//! which also checks that each call's kind and arguments match the recording.

use std::fmt;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::Cell;

/// The items of a uniform `choice` call, as the Python code passes them.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ChoiceItems<'a> {
    /// `choice([True, False])`: index 0 is `True`.
    Bools,
    /// `choice(cells)` over a list of cells (a multiset: duplicates count).
    Cells(&'a [Cell]),
    /// `choice(np.arange(n))`: an index in `0..n`.
    Indices(usize),
}

impl ChoiceItems<'_> {
    fn len(&self) -> usize {
        match self {
            ChoiceItems::Bools => 2,
            ChoiceItems::Cells(cells) => cells.len(),
            ChoiceItems::Indices(n) => *n,
        }
    }
}

/// A source of the random draws that the environments and the enemy policies make.
///
/// One source per environment instance is shared by the environment and its enemies, so
/// the draws form one ordered stream that a recorded trace can reproduce.
pub trait DrawSource {
    /// numpy `integers(lo, hi)`: a uniform integer in `[lo, hi)`; requires `lo < hi`.
    fn integers(&mut self, lo: i64, hi: i64) -> i64;
    /// numpy `choice(items)`: a uniform index into `items` (which must not be empty).
    fn choice(&mut self, items: ChoiceItems<'_>) -> usize;
    /// numpy `choice(items, p=p)`: an index drawn with probabilities `p` (one per item).
    fn choice_p(&mut self, items: ChoiceItems<'_>, p: &[f64]) -> usize;
    /// numpy `choice(n, k, replace=False)` with `k = out.len() <= n`: distinct indices
    /// into `0..n`, written to `out` in draw order.
    fn choice_distinct(&mut self, n: usize, out: &mut [usize]);
    /// numpy `shuffle(items)`: permutes `items` in place.
    fn shuffle(&mut self, items: &mut [usize]);
    /// numpy `uniform(lo, hi)`: a float in `[lo, hi)`.
    fn uniform(&mut self, lo: f64, hi: f64) -> f64;
}

/// The product's draw source: a ChaCha8 generator seeded by the user.
///
/// The stream is reproducible from the seed on every platform (ChaCha8 is portable); it is
/// not numpy's PCG64 stream, which ENVS.md §1.15 does not require.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct SeededDraws {
    rng: ChaCha8Rng,
}

impl SeededDraws {
    /// A generator seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        SeededDraws { rng: ChaCha8Rng::seed_from_u64(seed) }
    }
}

impl DrawSource for SeededDraws {
    fn integers(&mut self, lo: i64, hi: i64) -> i64 {
        self.rng.random_range(lo..hi)
    }

    fn choice(&mut self, items: ChoiceItems<'_>) -> usize {
        self.rng.random_range(0..items.len())
    }

    fn choice_p(&mut self, _items: ChoiceItems<'_>, p: &[f64]) -> usize {
        // numpy: cdf = cumsum(p) / sum(p); index = searchsorted(cdf, u, side="right").
        let total: f64 = p.iter().sum();
        let u: f64 = self.rng.random::<f64>() * total;
        let mut acc = 0.0;
        for (i, &pi) in p.iter().enumerate() {
            acc += pi;
            if u < acc {
                return i;
            }
        }
        p.len() - 1
    }

    fn choice_distinct(&mut self, n: usize, out: &mut [usize]) {
        // A partial Fisher-Yates shuffle: uniform over ordered k-subsets, like numpy's.
        let k = out.len();
        let mut pool: Vec<usize> = (0..n).collect();
        for (i, slot) in out.iter_mut().enumerate().take(k) {
            let j = self.rng.random_range(i..n);
            pool.swap(i, j);
            *slot = pool[i];
        }
    }

    fn shuffle(&mut self, items: &mut [usize]) {
        for i in (1..items.len()).rev() {
            let j = self.rng.random_range(0..=i);
            items.swap(i, j);
        }
    }

    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.rng.random::<f64>()
    }
}

/// One recorded draw of a Python trace: the call, its arguments and its result.
#[derive(Clone, Debug, PartialEq)]
pub enum Draw {
    /// `["integers", [lo, hi], value]`.
    Integers {
        /// Inclusive lower bound.
        lo: i64,
        /// Exclusive upper bound.
        hi: i64,
        /// The drawn integer.
        value: i64,
    },
    /// `["choice", [[true, false]], value]` or with `["p", [p0, p1]]`.
    ChoiceBool {
        /// The probabilities, if given.
        p: Option<Vec<f64>>,
        /// The drawn item.
        value: bool,
    },
    /// `["choice", [[[x, y], ...]], [x, y]]`: a uniform choice of a cell from a list.
    ChoiceCell {
        /// The candidate list.
        items: Vec<Cell>,
        /// The drawn cell.
        value: Cell,
    },
    /// `["choice", [n], i]`: a uniform choice from `np.arange(n)`.
    ChoiceIndex {
        /// Population size.
        n: usize,
        /// The drawn index.
        value: usize,
    },
    /// `["choice", [n, k, ["replace", false]], [i, ...]]`.
    ChoiceDistinct {
        /// Population size.
        n: usize,
        /// The drawn indices (k of them).
        value: Vec<usize>,
    },
    /// `["shuffle", [], [i, ...]]`: the list after shuffling.
    Shuffle {
        /// The shuffled list.
        value: Vec<usize>,
    },
    /// `["uniform", [lo, hi], value]`.
    Uniform {
        /// Lower bound.
        lo: f64,
        /// Upper bound.
        hi: f64,
        /// The drawn float.
        value: f64,
    },
}

impl fmt::Display for Draw {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Draw::Integers { lo, hi, value } => write!(f, "integers({lo}, {hi}) -> {value}"),
            Draw::ChoiceBool { p: None, value } => write!(f, "choice([True, False]) -> {value}"),
            Draw::ChoiceBool { p: Some(p), value } => write!(f, "choice([True, False], p={p:?}) -> {value}"),
            Draw::ChoiceCell { items, value } => write!(f, "choice({items:?}) -> {value:?}"),
            Draw::ChoiceIndex { n, value } => write!(f, "choice(arange({n})) -> {value}"),
            Draw::ChoiceDistinct { n, value } => write!(f, "choice({n}, {}, replace=False) -> {value:?}", value.len()),
            Draw::Shuffle { value } => write!(f, "shuffle(..) -> {value:?}"),
            Draw::Uniform { lo, hi, value } => write!(f, "uniform({lo}, {hi}) -> {value}"),
        }
    }
}

/// A mismatch between the calls an environment made and a recorded trace.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ReplayError {
    /// The environment made a call that the recording does not have.
    #[error("draw #{index}: the environment called {call}, but the recording has no more draws")]
    Exhausted {
        /// Position of the call in the stream.
        index: usize,
        /// The call, described.
        call: String,
    },
    /// The environment made a different call than recorded.
    #[error("draw #{index}: the environment called {call}, but the recording has {recorded}")]
    Mismatch {
        /// Position of the call in the stream.
        index: usize,
        /// The call, described.
        call: String,
        /// The recorded draw.
        recorded: Draw,
    },
    /// The recording has draws the environment did not make.
    #[error("the recording has {left} draws that the environment did not make, the first is {first}")]
    Unused {
        /// How many draws are left.
        left: usize,
        /// The first unused draw.
        first: Draw,
    },
}

/// A draw source that feeds recorded draws back, checking each call against the record.
///
/// The first mismatch is stored (and a harmless value returned, so the environment never
/// panics); [`ReplayDraws::check`] reports it.
#[derive(Clone, Debug, Default)]
pub struct ReplayDraws {
    draws: Vec<Draw>,
    next: usize,
    error: Option<ReplayError>,
}

impl ReplayDraws {
    /// A replay of `draws`, in order.
    pub fn new(draws: Vec<Draw>) -> Self {
        ReplayDraws { draws, next: 0, error: None }
    }

    /// Appends more recorded draws (for example those of the next trace record).
    pub fn extend(&mut self, draws: impl IntoIterator<Item = Draw>) {
        self.draws.extend(draws);
    }

    /// The first mismatch so far, or recorded draws left over.
    pub fn check(&self) -> Result<(), ReplayError> {
        if let Some(e) = &self.error {
            return Err(e.clone());
        }
        match self.draws.get(self.next) {
            Some(first) => Err(ReplayError::Unused { left: self.draws.len() - self.next, first: first.clone() }),
            None => Ok(()),
        }
    }

    fn take(&mut self, call: impl FnOnce() -> String) -> Option<Draw> {
        if self.error.is_some() {
            return None;
        }
        let index = self.next;
        match self.draws.get(index) {
            Some(d) => {
                self.next += 1;
                Some(d.clone())
            }
            None => {
                self.error = Some(ReplayError::Exhausted { index, call: call() });
                None
            }
        }
    }

    fn mismatch(&mut self, call: String, recorded: Draw) {
        if self.error.is_none() {
            self.error = Some(ReplayError::Mismatch { index: self.next - 1, call, recorded });
        }
    }
}

impl DrawSource for ReplayDraws {
    fn integers(&mut self, lo: i64, hi: i64) -> i64 {
        let call = || format!("integers({lo}, {hi})");
        match self.take(call) {
            Some(Draw::Integers { lo: l, hi: h, value }) if l == lo && h == hi && (lo..hi).contains(&value) => value,
            Some(other) => {
                self.mismatch(call(), other);
                lo
            }
            None => lo,
        }
    }

    fn choice(&mut self, items: ChoiceItems<'_>) -> usize {
        let call = || format!("choice({items:?})");
        match (self.take(call), items) {
            (Some(Draw::ChoiceBool { p: None, value }), ChoiceItems::Bools) => usize::from(!value),
            (Some(Draw::ChoiceCell { items: rec, value }), ChoiceItems::Cells(cells)) if rec == cells => {
                match cells.iter().position(|c| *c == value) {
                    Some(i) => i,
                    None => {
                        self.mismatch(call(), Draw::ChoiceCell { items: rec, value });
                        0
                    }
                }
            }
            (Some(Draw::ChoiceIndex { n, value }), ChoiceItems::Indices(m)) if n == m && value < n => value,
            (Some(other), _) => {
                self.mismatch(call(), other);
                0
            }
            (None, _) => 0,
        }
    }

    fn choice_p(&mut self, items: ChoiceItems<'_>, p: &[f64]) -> usize {
        let call = || format!("choice({items:?}, p={p:?})");
        match (self.take(call), items) {
            (Some(Draw::ChoiceBool { p: Some(rp), value }), ChoiceItems::Bools) if rp == p => usize::from(!value),
            (Some(other), _) => {
                self.mismatch(call(), other);
                0
            }
            (None, _) => 0,
        }
    }

    fn choice_distinct(&mut self, n: usize, out: &mut [usize]) {
        let k = out.len();
        let call = || format!("choice({n}, {k}, replace=False)");
        match self.take(call) {
            Some(Draw::ChoiceDistinct { n: rn, value }) if rn == n && value.len() == k && distinct_below(&value, n) => {
                out.copy_from_slice(&value);
            }
            Some(other) => {
                self.mismatch(call(), other);
                out.iter_mut().enumerate().for_each(|(i, o)| *o = i);
            }
            None => out.iter_mut().enumerate().for_each(|(i, o)| *o = i),
        }
    }

    fn shuffle(&mut self, items: &mut [usize]) {
        let call = || format!("shuffle({items:?})");
        match self.take(call) {
            Some(Draw::Shuffle { value }) if is_permutation_of(&value, items) => items.copy_from_slice(&value),
            Some(other) => self.mismatch(call(), other),
            None => {}
        }
    }

    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        let call = || format!("uniform({lo}, {hi})");
        match self.take(call) {
            Some(Draw::Uniform { lo: l, hi: h, value }) if l == lo && h == hi => value,
            Some(other) => {
                self.mismatch(call(), other);
                lo
            }
            None => lo,
        }
    }
}

fn distinct_below(values: &[usize], n: usize) -> bool {
    values.iter().enumerate().all(|(i, v)| *v < n && !values[..i].contains(v))
}

fn is_permutation_of(shuffled: &[usize], items: &[usize]) -> bool {
    let mut a = shuffled.to_vec();
    let mut b = items.to_vec();
    a.sort_unstable();
    b.sort_unstable();
    a == b
}

/// Parses one draw of the traces' JSON format (`["integers", [0, 5], 3]`, ...).
pub fn parse_draw(value: &serde_json::Value) -> Result<Draw, String> {
    use serde_json::Value;
    let bad = || format!("not a recorded draw: {value}");
    let [Value::String(kind), args, result] = value.as_array().map(Vec::as_slice).ok_or_else(bad)? else {
        return Err(bad());
    };
    let args = args.as_array().ok_or_else(bad)?;
    let int = |v: &Value| v.as_i64().ok_or_else(bad);
    let indices = |v: &Value| -> Result<Vec<usize>, String> {
        v.as_array().ok_or_else(bad)?.iter().map(|i| int(i).map(|i| i as usize)).collect()
    };
    match kind.as_str() {
        "integers" => match args.as_slice() {
            [lo, hi] => Ok(Draw::Integers { lo: int(lo)?, hi: int(hi)?, value: int(result)? }),
            _ => Err(bad()),
        },
        "uniform" => match args.as_slice() {
            [lo, hi] => Ok(Draw::Uniform {
                lo: lo.as_f64().ok_or_else(bad)?,
                hi: hi.as_f64().ok_or_else(bad)?,
                value: result.as_f64().ok_or_else(bad)?,
            }),
            _ => Err(bad()),
        },
        "shuffle" => Ok(Draw::Shuffle { value: indices(result)? }),
        "choice" => parse_choice(args, result).ok_or_else(bad),
        _ => Err(bad()),
    }
}

fn parse_choice(args: &[serde_json::Value], result: &serde_json::Value) -> Option<Draw> {
    use serde_json::Value;
    let cell = |v: &Value| match v.as_array().map(Vec::as_slice) {
        Some([x, y]) => Some(Cell::new(x.as_i64()? as i32, y.as_i64()? as i32)),
        _ => None,
    };
    match args {
        [Value::Number(n), Value::Number(_), opt] if opt.get(0)?.as_str()? == "replace" => {
            let value = result.as_array()?.iter().map(|i| i.as_u64().map(|i| i as usize)).collect::<Option<_>>()?;
            Some(Draw::ChoiceDistinct { n: n.as_u64()? as usize, value })
        }
        [Value::Array(items), rest @ ..] if items.first().is_some_and(Value::is_boolean) => {
            let p = match rest {
                [] => None,
                [opt] if opt.get(0)?.as_str()? == "p" => {
                    Some(opt.get(1)?.as_array()?.iter().map(Value::as_f64).collect::<Option<Vec<_>>>()?)
                }
                _ => return None,
            };
            Some(Draw::ChoiceBool { p, value: result.as_bool()? })
        }
        [Value::Number(n)] => Some(Draw::ChoiceIndex { n: n.as_u64()? as usize, value: result.as_u64()? as usize }),
        [Value::Array(items)] => {
            let items = items.iter().map(cell).collect::<Option<Vec<_>>>()?;
            Some(Draw::ChoiceCell { items, value: cell(result)? })
        }
        _ => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeded_draws_are_reproducible_and_in_range() {
        let mut a = SeededDraws::new(7);
        let mut b = SeededDraws::new(7);
        for _ in 0..1000 {
            let x = a.integers(0, 5);
            assert_eq!(x, b.integers(0, 5));
            assert!((0..5).contains(&x));
        }
        let mut out = [0usize; 3];
        a.choice_distinct(5, &mut out);
        assert!(distinct_below(&out, 5));
    }

    #[test]
    fn seeded_choice_p_follows_the_probabilities() {
        let mut d = SeededDraws::new(1);
        let n = 100_000;
        let hits = (0..n).filter(|_| d.choice_p(ChoiceItems::Bools, &[0.75, 0.25]) == 0).count();
        let frac = hits as f64 / n as f64;
        assert!((frac - 0.75).abs() < 0.01, "{frac}");
    }

    #[test]
    fn replay_checks_kind_and_arguments() {
        let mut r = ReplayDraws::new(vec![Draw::Integers { lo: 0, hi: 5, value: 3 }]);
        assert_eq!(r.integers(0, 5), 3);
        assert_eq!(r.check(), Ok(()));
        let mut r = ReplayDraws::new(vec![Draw::Integers { lo: 0, hi: 48, value: 3 }]);
        r.integers(0, 5);
        assert!(matches!(r.check(), Err(ReplayError::Mismatch { index: 0, .. })));
        let mut r = ReplayDraws::new(vec![]);
        r.uniform(0.0, 1.0);
        assert!(matches!(r.check(), Err(ReplayError::Exhausted { index: 0, .. })));
    }

    #[test]
    fn parse_draw_reads_every_trace_form() {
        let parse = |s: &str| parse_draw(&serde_json::from_str(s).unwrap()).unwrap();
        assert_eq!(parse(r#"["integers", [0, 5], 3]"#), Draw::Integers { lo: 0, hi: 5, value: 3 });
        assert_eq!(parse(r#"["choice", [[true, false]], true]"#), Draw::ChoiceBool { p: None, value: true });
        assert_eq!(
            parse(r#"["choice", [[true, false], ["p", [0.75, 0.25]]], false]"#),
            Draw::ChoiceBool { p: Some(vec![0.75, 0.25]), value: false }
        );
        assert_eq!(
            parse(r#"["choice", [48, 2, ["replace", false]], [10, 39]]"#),
            Draw::ChoiceDistinct { n: 48, value: vec![10, 39] }
        );
        assert_eq!(parse(r#"["shuffle", [], [0, 2, 3, 1]]"#), Draw::Shuffle { value: vec![0, 2, 3, 1] });
        assert_eq!(
            parse(r#"["choice", [[[4, 5], [5, 1]]], [5, 1]]"#),
            Draw::ChoiceCell { items: vec![Cell::new(4, 5), Cell::new(5, 1)], value: Cell::new(5, 1) }
        );
    }
}
