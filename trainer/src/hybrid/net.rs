//! The spiking network of `SNN_v2.py` and its reward-modulated STDP, one network step per
//! call: fixed sparse input → hidden layer, learned winner-take-all place layer, learned
//! winner-take-all action layer (one group of neurons per action dimension).

use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::HybridConfig;
use crate::model::standard_normal;

/// Hidden threshold: a hidden unit spikes when its summed input is at least 1.
pub const HIDDEN_THRESHOLD: i32 = 1;
/// The place weights' bounds (`np.clip(h_place_w, -10, 1)`).
pub const PLACE_W_BOUNDS: (f32, f32) = (-10.0, 1.0);
/// The action weights' bounds (`np.clip(place_act_w, 0, 1)`).
pub const ACTION_W_BOUNDS: (f32, f32) = (0.0, 1.0);
/// Place voltages are clipped to this range after every step; the winner is set to its low end.
pub const PLACE_V_BOUNDS: (f32, f32) = (-1.0, 1.0);

/// The weights: fixed input → hidden, learned hidden → place and place → action.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Network {
    /// Input bits.
    pub n_input: usize,
    /// Hidden units.
    pub n_hidden: usize,
    /// Place units.
    pub n_place: usize,
    /// Action dimensions, each a winner-take-all group.
    pub groups: usize,
    /// Neurons per group.
    pub per_group: usize,
    /// Per input bit, the hidden units it excites (weight +1), ascending.
    pub input_on: Vec<Vec<u32>>,
    /// Per input bit, the hidden units it inhibits (weight −1), ascending, disjoint from
    /// `input_on` (the inhibitory draw overwrites, as in `generate_in_h_w`).
    pub input_off: Vec<Vec<u32>>,
    /// Hidden → place weights, `n_hidden × n_place`, row-major.
    pub hidden_place: Vec<f32>,
    /// Place → action weights, `n_place × (groups · per_group)`, row-major.
    pub place_action: Vec<f32>,
}

/// One environment's state of the network: the place voltages carried from step to step and
/// the two eligibility traces.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Traces {
    /// Place voltages (in `PLACE_V_BOUNDS`).
    pub place_v: Vec<f32>,
    /// Hidden → place eligibility, `n_hidden × n_place`, in [−1, 1].
    pub hidden_place: Vec<f32>,
    /// Place → action eligibility, `n_place × n_action`, in [0, 1].
    pub place_action: Vec<f32>,
}

/// What one network step did, for the activity columns and the cost estimate.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepActivity {
    /// Hidden units that spiked.
    pub hidden_spikes: usize,
    /// The largest hidden voltage.
    pub max_hidden_v: i32,
    /// The winning place unit.
    pub winner: usize,
    /// The winner's voltage before its reset.
    pub winner_v: f32,
    /// Synaptic events: input → hidden, hidden → place and place → action.
    pub synops: usize,
}

/// The schedules' values at one network step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Schedule {
    /// Place-layer noise deviation.
    pub place_noise: f32,
    /// Action-layer noise deviation (annealed).
    pub action_noise: f32,
    /// Place eligibility time constant (growing).
    pub tau_e_place: f32,
    /// Action eligibility time constant (growing).
    pub tau_e_action: f32,
    /// Place weight retention per step, `1 − 1/τ`.
    pub place_decay: f32,
    /// Action weight retention per step.
    pub action_decay: f32,
}

impl Schedule {
    /// The values at network step `k` (1-based), linear from start to end over the configured
    /// steps and constant afterwards (`learn()` adds the rate before each step and caps it).
    pub fn at(c: &HybridConfig, k: u64) -> Schedule {
        let lerp = |(a, b): (f64, f64), steps: u64| a + (b - a) * (k as f64 / steps as f64).min(1.0);
        Schedule {
            place_noise: c.place_noise as f32,
            action_noise: lerp(c.action_noise, c.action_noise_steps) as f32,
            tau_e_place: lerp(c.tau_e_place, c.tau_e_steps) as f32,
            tau_e_action: lerp(c.tau_e_action, c.tau_e_steps) as f32,
            place_decay: (1.0 - 1.0 / c.weight_decay.0) as f32,
            action_decay: (1.0 - 1.0 / c.weight_decay.1) as f32,
        }
    }
}

impl Network {
    /// A network for `n_input` bits and `groups` action dimensions of `per_group` neurons, with
    /// the fixed input weights drawn from `rng` and the learned weights at zero (`SNN_v2.py`).
    pub fn new(c: &HybridConfig, n_input: usize, groups: usize, per_group: usize, rng: &mut ChaCha8Rng) -> Network {
        let (mut input_on, mut input_off) = (Vec::with_capacity(n_input), Vec::with_capacity(n_input));
        for i in 0..n_input {
            let on = draw_window(i, n_input, c.n_hidden, c.on_window, c.on_fraction, rng);
            let off = draw_window(i, n_input, c.n_hidden, c.off_window, c.off_fraction, rng);
            input_on.push(on.into_iter().filter(|h| !off.contains(h)).collect());
            input_off.push(off);
        }
        Network {
            n_input,
            n_hidden: c.n_hidden,
            n_place: c.n_place,
            groups,
            per_group,
            input_on,
            input_off,
            hidden_place: vec![0.0; c.n_hidden * c.n_place],
            place_action: vec![0.0; c.n_place * groups * per_group],
        }
    }

    /// Action neurons.
    pub fn n_action(&self) -> usize {
        self.groups * self.per_group
    }

    /// Fresh state for one environment: zero voltages and traces.
    pub fn traces(&self) -> Traces {
        Traces {
            place_v: vec![0.0; self.n_place],
            hidden_place: vec![0.0; self.n_hidden * self.n_place],
            place_action: vec![0.0; self.n_place * self.n_action()],
        }
    }

    /// The hidden layer: integrate the active bits' weights, spike at the threshold; voltages
    /// start from zero every step (`hidden_v *= 0`). Writes the spiking units into `spikes`.
    pub fn hidden(&self, active: &[usize], v: &mut Vec<i32>, spikes: &mut Vec<usize>, act: &mut StepActivity) {
        v.clear();
        v.resize(self.n_hidden, 0);
        for &i in active {
            self.input_on[i].iter().for_each(|&h| v[h as usize] += 1);
            self.input_off[i].iter().for_each(|&h| v[h as usize] -= 1);
            act.synops += self.input_on[i].len() + self.input_off[i].len();
        }
        spikes.clear();
        spikes.extend((0..self.n_hidden).filter(|&h| v[h] >= HIDDEN_THRESHOLD));
        act.hidden_spikes = spikes.len();
        act.max_hidden_v = v.iter().copied().max().unwrap_or(0);
    }

    /// Adds the spiking hidden units' place weights to `place_v`.
    fn place_input(&self, spikes: &[usize], place_v: &mut [f32], act: &mut StepActivity) {
        let np = self.n_place;
        for &h in spikes {
            let row = &self.hidden_place[h * np..(h + 1) * np];
            place_v.iter_mut().zip(row).for_each(|(v, w)| *v += w);
        }
        act.synops += spikes.len() * np;
    }

    /// The place layer's winner-take-all: the first largest voltage spikes and is set to −1,
    /// then every voltage is clipped to [−1, 1].
    fn place_wta(place_v: &mut [f32], act: &mut StepActivity) -> usize {
        let winner = argmax(place_v);
        act.winner = winner;
        act.winner_v = place_v[winner];
        place_v[winner] = PLACE_V_BOUNDS.0;
        place_v.iter_mut().for_each(|v| *v = v.clamp(PLACE_V_BOUNDS.0, PLACE_V_BOUNDS.1));
        winner
    }

    /// The action layer: the winner's row of weights plus `noise`, one winner per group
    /// (indices into the whole layer). The voltages start from zero every step.
    fn actions(&self, winner: usize, noise: &[f32], chosen: &mut Vec<usize>, act: &mut StepActivity) {
        let na = self.n_action();
        let row = &self.place_action[winner * na..(winner + 1) * na];
        let v: Vec<f32> = row.iter().zip(noise.iter().chain(std::iter::repeat(&0.0))).map(|(w, n)| w + n).collect();
        chosen.clear();
        chosen.extend(
            (0..self.groups).map(|g| g * self.per_group + argmax(&v[g * self.per_group..(g + 1) * self.per_group])),
        );
        act.synops += na;
    }

    /// A greedy decision (no noise, no learning): hidden spikes, the place winner from the
    /// carried `place_v`, the action winners. Writes the chosen neurons into `chosen`.
    pub fn greedy(
        &self,
        active: &[usize],
        place_v: &mut [f32],
        scratch: &mut Scratch,
        chosen: &mut Vec<usize>,
    ) -> StepActivity {
        let mut act = StepActivity::default();
        self.hidden(active, &mut scratch.hidden_v, &mut scratch.spikes, &mut act);
        self.place_input(&scratch.spikes, place_v, &mut act);
        let winner = Network::place_wta(place_v, &mut act);
        self.actions(winner, &[], chosen, &mut act);
        act
    }

    /// One learning step of `step_net`: the rewards update the weights through the traces
    /// left by the previous step, then the weights decay, then the network runs with noise and
    /// the traces take this step's spikes (see the module documentation of
    /// [`crate::hybrid`] for the order and the rules).
    #[allow(clippy::too_many_arguments)] // the step's inputs and its reusable buffers
    pub fn learn_step(
        &mut self,
        s: &Schedule,
        traces: &mut Traces,
        active: &[usize],
        reward: f32,
        rng: &mut ChaCha8Rng,
        scratch: &mut Scratch,
        chosen: &mut Vec<usize>,
    ) -> StepActivity {
        let mut act = StepActivity::default();
        self.hidden(active, &mut scratch.hidden_v, &mut scratch.spikes, &mut act);
        reinforce(&mut self.hidden_place, &traces.hidden_place, reward, PLACE_W_BOUNDS, s.place_decay);
        self.place_input(&scratch.spikes, &mut traces.place_v, &mut act);
        for v in &mut traces.place_v {
            *v += (standard_normal(rng) * f64::from(s.place_noise)) as f32;
        }
        let winner = Network::place_wta(&mut traces.place_v, &mut act);
        // Hidden trace: +1 for spiking, −1 for silent units, added to the winner's column.
        let np = self.n_place;
        decay(&mut traces.hidden_place, s.tau_e_place);
        let mut spiking = scratch.spikes.iter().peekable();
        for h in 0..self.n_hidden {
            let spiked = spiking.next_if_eq(&&h).is_some();
            let z = &mut traces.hidden_place[h * np + winner];
            *z = (*z + if spiked { 1.0 } else { -1.0 }).clamp(-1.0, 1.0);
        }
        reinforce(&mut self.place_action, &traces.place_action, reward, ACTION_W_BOUNDS, s.action_decay);
        let na = self.n_action();
        scratch.noise.clear();
        scratch.noise.extend((0..na).map(|_| (standard_normal(rng) * f64::from(s.action_noise)) as f32));
        self.actions(winner, &scratch.noise, chosen, &mut act);
        // Place trace: 1 for the winner only, added to the chosen actions' columns, capped at 1.
        decay(&mut traces.place_action, s.tau_e_action);
        for &a in chosen.iter() {
            let z = &mut traces.place_action[winner * na + a];
            *z = (*z + 1.0).min(1.0);
        }
        act
    }
}

/// Reusable buffers of a network step.
#[derive(Clone, Debug, Default)]
pub struct Scratch {
    hidden_v: Vec<i32>,
    spikes: Vec<usize>,
    noise: Vec<f32>,
}

/// `w ← clip(w + z · reward, lo, hi)`, then `w ← w · retention`. With no reward the first
/// step is the identity (the weights already lie within the bounds, which contain 0), so it
/// is skipped.
pub fn reinforce(w: &mut [f32], z: &[f32], reward: f32, (lo, hi): (f32, f32), retention: f32) {
    if reward != 0.0 {
        w.iter_mut().zip(z).for_each(|(w, z)| *w = (*w + z * reward).clamp(lo, hi));
    }
    scale(w, retention);
}

/// `z ← z · (1 − 1/τ)`.
fn decay(z: &mut [f32], tau: f32) {
    scale(z, 1.0 - 1.0 / tau);
}

/// `x ← x · keep`, with results below f32's smallest normal number (1.2e−38) set to zero: a
/// decaying weight or trace would otherwise spend hundreds of steps as a subnormal, which
/// x86 multiplies about 100 times slower (the CPU's flush-to-zero mode, done by hand). A
/// value that small changes no sum a winner is chosen by.
fn scale(x: &mut [f32], keep: f32) {
    x.iter_mut().for_each(|x| {
        let v = *x * keep;
        *x = if v.abs() < f32::MIN_POSITIVE { 0.0 } else { v };
    });
}

/// The index of the first largest value (`np.argmax`); 0 for an empty slice.
pub fn argmax(v: &[f32]) -> usize {
    let mut best = 0;
    for (i, &x) in v.iter().enumerate() {
        if x > v[best] {
            best = i;
        }
    }
    best
}

/// `generate_in_h_w` for one input and one sign: a window of half-width `window · n_hidden`
/// around `(i / n_input) · n_hidden`, shifted to lie inside the layer, shuffled, and its first
/// `⌊fraction · n_hidden⌋` units taken; returned ascending. As in the original, the window's
/// end is exclusive and never reaches the last hidden unit (`min(N_hidden − 1, stop)`).
fn draw_window(
    i: usize,
    n_input: usize,
    n_hidden: usize,
    window: f64,
    fraction: f64,
    rng: &mut ChaCha8Rng,
) -> Vec<u32> {
    let h = n_hidden as i64;
    let center = i as f64 / n_input as f64 * n_hidden as f64;
    // Python's int() truncates toward zero, as `as i64` does.
    let (mut start, mut stop) =
        ((center - window * n_hidden as f64) as i64, (center + window * n_hidden as f64) as i64);
    if stop >= h {
        let d = stop - h + 1;
        (start, stop) = (start - d, stop - d);
    } else if start < 0 {
        let d = -start;
        (start, stop) = (start + d, stop + d);
    }
    let mut units: Vec<u32> = (start.max(0)..stop.min(h - 1)).map(|u| u as u32).collect();
    for j in (1..units.len()).rev() {
        units.swap(j, rng.random_range(0..=j));
    }
    units.truncate((fraction * n_hidden as f64) as usize);
    units.sort_unstable();
    units
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// A network of 2 input bits, 3 hidden units, 2 place units and one group of 2 actions
    /// with hand-set weights.
    fn tiny() -> Network {
        Network {
            n_input: 2,
            n_hidden: 3,
            n_place: 2,
            groups: 1,
            per_group: 2,
            input_on: vec![vec![0, 1], vec![2]],
            input_off: vec![vec![2], vec![]],
            hidden_place: vec![0.5, -0.25, 0.0, 0.75, 0.25, 0.0],
            place_action: vec![0.2, 0.1, 0.0, 0.6],
        }
    }

    fn no_noise(tau_place: f32, tau_action: f32) -> Schedule {
        Schedule {
            place_noise: 0.0,
            action_noise: 0.0,
            tau_e_place: tau_place,
            tau_e_action: tau_action,
            place_decay: 0.5,
            action_decay: 0.9,
        }
    }

    #[test]
    fn r_stdp_step_matches_the_rules_by_hand() {
        let mut net = tiny();
        let mut tr = net.traces();
        tr.hidden_place = vec![0.5, 0.0, -1.0, 0.2, 0.0, 1.0];
        tr.place_action = vec![0.0, 1.0, 0.4, 0.0];
        tr.place_v = vec![0.3, -0.5];
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let (mut scratch, mut chosen) = (Scratch::default(), Vec::new());
        // Input bit 0 only: hidden v = [1, 1, −1] → units 0 and 1 spike.
        let act = net.learn_step(&no_noise(2.0, 4.0), &mut tr, &[0], 1.0, &mut rng, &mut scratch, &mut chosen);
        assert_eq!((act.hidden_spikes, act.max_hidden_v), (2, 1));
        // Place weights: clip(w + z, −10, 1) · 0.5 = [1, −.25, −1, .95, .25, 1] · 0.5.
        assert_eq!(net.hidden_place, vec![0.5, -0.125, -0.5, 0.475, 0.125, 0.5]);
        // Place input from hidden 0 and 1: [0.5 − 0.5, −0.125 + 0.475] = [0, 0.35], plus the
        // carried [0.3, −0.5] → [0.3, −0.15]; unit 0 wins, is reset to −1.
        assert_eq!((act.winner, act.winner_v), (0, 0.3));
        assert_eq!(tr.place_v, vec![-1.0, -0.15]);
        // Place trace: halved (τ = 2), then +1, +1, −1 on column 0 for hidden [spike, spike,
        // silent] → [0.25 + 1, 0, −0.5 + 1, 0.1, 0 − 1, 0.5], clipped to [−1, 1].
        assert_eq!(tr.hidden_place, vec![1.0, 0.0, 0.5, 0.1, -1.0, 0.5]);
        // Action weights: clip(w + z, 0, 1) · 0.9 = [0.2, 1, 0.4, 0.6] · 0.9.
        let expect = [0.2f32, 1.0, 0.4, 0.6].map(|w| w * 0.9);
        assert_eq!(net.place_action, expect.to_vec());
        // The winner's row [0.18, 0.9]: action 1. Trace ·0.75 (τ = 4), +1 at (place 0, action 1).
        assert_eq!(chosen, vec![1]);
        assert_eq!(tr.place_action, vec![0.0, 1.0, 0.3, 0.0]);
        assert_eq!(act.synops, 3 + 2 * 2 + 2);
    }

    #[test]
    fn without_reward_the_weights_only_decay() {
        let mut net = tiny();
        let before = net.clone();
        let mut tr = net.traces();
        tr.hidden_place.fill(1.0);
        tr.place_action.fill(1.0);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        net.learn_step(&no_noise(2.0, 2.0), &mut tr, &[1], 0.0, &mut rng, &mut Scratch::default(), &mut Vec::new());
        let halved: Vec<f32> = before.hidden_place.iter().map(|w| w * 0.5).collect();
        assert_eq!(net.hidden_place, halved);
        let kept: Vec<f32> = before.place_action.iter().map(|w| w * 0.9).collect();
        assert_eq!(net.place_action, kept);
    }

    #[test]
    fn winner_take_all_picks_the_first_largest_per_group() {
        assert_eq!(argmax(&[0.1, 0.7, 0.7, -2.0]), 1);
        assert_eq!(argmax(&[0.0, 0.0]), 0);
        let mut net = tiny();
        net.groups = 2;
        net.per_group = 2;
        net.hidden_place = vec![0.5, -0.25, 0.0, 0.75, 0.0, 0.0];
        net.place_action = vec![0.0, 0.5, 0.5, 0.5, 0.9, 0.1, 0.0, 0.3];
        let mut place_v = vec![0.0, 0.0];
        let mut chosen = Vec::new();
        // Bit 1 → hidden 2 spikes → place input [0, 0]; the tie goes to place 0 and to the
        // first action of group 1.
        let act = net.greedy(&[1], &mut place_v, &mut Scratch::default(), &mut chosen);
        assert_eq!((act.winner, chosen.clone()), (0, vec![1, 2]));
        assert_eq!(place_v, vec![-1.0, 0.0]);
        // The winner's reset hands the next step to place 1.
        net.greedy(&[1], &mut place_v, &mut Scratch::default(), &mut chosen);
        assert_eq!(chosen, vec![0, 3]);
    }

    #[test]
    fn input_windows_follow_generate_in_h_w() {
        let c = HybridConfig::default();
        let net = Network::new(&c, 60, 1, 5, &mut ChaCha8Rng::seed_from_u64(3));
        for i in 0..60 {
            let off = &net.input_off[i];
            assert_eq!(off.len(), 100);
            // The inhibitory window: ±250 units around 16.7 · i, shifted inside [0, 999).
            let center = (i as f64 / 60.0 * 1000.0) as i64;
            let lo = (center - 250).clamp(0, 499) as u32;
            assert!(off.iter().all(|&h| h >= lo && h < lo + 500 && h < 999), "input {i}: {off:?}");
            // 50 excitatory draws over the whole layer, minus those the inhibitory draw took.
            assert!(net.input_on[i].len() <= 50 && net.input_on[i].len() >= 30);
            assert!(net.input_on[i].iter().all(|h| !off.contains(h) && *h < 999));
        }
    }
}
