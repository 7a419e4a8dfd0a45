//! The report model of `s2act reproduce`: named rows and results that serialize to
//! `report.json`, and the summaries computed from them (means over seeds, targets).

use std::path::PathBuf;

use s2act_trainer::run::IterationMetrics;
use serde::Serialize;

use super::Settings;
use crate::calibrate::CalibrationReport;
use crate::cmd::eval::EvalReport;
use crate::cmd::sweep::task::SpikingChipOutcome;
use crate::policy::ChipStats;
use s2act_trainer::config::Method;

/// One training seed of one scenario, trained and evaluated.
#[derive(Serialize)]
pub struct SeedResult {
    /// The training seed.
    pub seed: u64,
    /// The run directory.
    pub run_dir: PathBuf,
    /// Environment steps trained.
    pub env_steps: u64,
    /// Training wall time, seconds (summed over resumed parts).
    pub train_wall_s: f64,
    /// Iterations this invocation trained (0 when the run directory already held the whole run).
    pub iterations_trained_now: u64,
    /// Success rate of the training episodes over the last 100 (sampled actions).
    pub final_train_success: Option<f64>,
    /// The float policy.
    pub float: EvalReport,
    /// The chip policy with host spike input (the compiler's default), unless the sweep
    /// leaves that encoding out.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chip_spike: Option<ChipResult>,
    /// The chip policy with bias input.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chip_bias: Option<ChipResult>,
    /// The chip policy with on-chip rate-encoded input.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chip_rate: Option<ChipResult>,
    /// The training curve (plotted, not serialized: it is the run's metrics.csv).
    #[serde(skip)]
    pub metrics: Vec<IterationMetrics>,
}

impl SeedResult {
    /// The chip results in table order (spike, bias, rate), with their encodings' names.
    pub fn chips(&self) -> Vec<(&'static str, &ChipResult)> {
        let all = [("spike", &self.chip_spike), ("bias", &self.chip_bias), ("rate", &self.chip_rate)];
        all.into_iter().filter_map(|(name, c)| Some((name, c.as_ref()?))).collect()
    }
}

/// One chip evaluation of one seed: the closed-loop result and the compiler's own check.
#[derive(Serialize)]
pub struct ChipResult {
    /// The closed-loop evaluation on the simulator.
    #[serde(flatten)]
    pub eval: EvalReport,
    /// Relative output error of the quantized graph (the compiler's check).
    pub quant_error: f64,
    /// The closed-loop calibration: the chip's output gain and relative RMSE on held-out
    /// calibration observations, before and after correction.
    pub calibration: CalibrationReport,
    /// The scatter plot of chip on float over the held-out calibration observations, as its
    /// task drew it (first seed only; not serialized: the calibration report carries its
    /// summary).
    #[serde(skip)]
    pub fidelity_plot: Option<PathBuf>,
}

/// One training seed of a baseline (METHOD.md §6), trained and evaluated.
#[derive(Serialize)]
pub struct BaselineSeed {
    /// The training seed.
    pub seed: u64,
    /// The run directory.
    pub run_dir: PathBuf,
    /// Environment steps trained.
    pub env_steps: u64,
    /// Training wall time, seconds.
    pub train_wall_s: f64,
    /// Iterations this invocation trained.
    pub iterations_trained_now: u64,
    /// Success rate of the last 100 training episodes.
    pub final_train_success: Option<f64>,
    /// Its own float model (PopSAN's spiking float model; RSNN's and Hybrid SNN's software
    /// simulations).
    pub float: EvalReport,
    /// On the chip (PopSAN only), with its agreement with the float model.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chip: Option<SpikingChipOutcome>,
    /// The training curve (plotted, not serialized).
    #[serde(skip)]
    pub metrics: Vec<IterationMetrics>,
}

/// One baseline's part of a scenario's table.
#[derive(Serialize)]
pub struct BaselineReport {
    /// The method (`ann`, `popsan`, `rsnn`, `hybrid-snn`).
    pub method: &'static str,
    /// Per seed.
    pub seeds: Vec<BaselineSeed>,
    /// Its rows: the float (or software) model, then the chip where the chip runs it.
    pub rows: Vec<Row>,
}

/// A baseline's rows from its seeds.
pub fn baseline_report(
    method: Method,
    seeds: Vec<BaselineSeed>,
    names: &[&'static str],
    profile: &str,
) -> BaselineReport {
    let pct = |f: &dyn Fn(&BaselineSeed) -> &EvalReport| -> Vec<(&'static str, MeanStd)> {
        names.iter().map(|&n| (n, MeanStd::of(seeds.iter().map(|r| 100.0 * f(r).stats.outcomes[n])))).collect()
    };
    let (label, hardware) = match method {
        Method::Ann => ("ANN (ReLU MLP, PPO)", "CPU (reference interpreter)"),
        Method::Popsan => ("PopSAN, spiking float model", "CPU (float spiking model)"),
        Method::Rsnn => {
            ("RSNN (LSNN, e-prop)", "CPU (software spiking simulation; Loihi 1 has no threshold adaptation)")
        }
        Method::HybridSnn => ("Hybrid SNN (R-STDP)", "CPU (software spiking simulation; winner-take-all layers)"),
        Method::S2act => ("S2Act", "CPU"),
    };
    let mut rows = vec![Row {
        method: label.into(),
        hardware: hardware.into(),
        epi_j: None,
        mint_ms: MeanStd::of(seeds.iter().map(|r| r.float.stats.mean_inference_ms)),
        sim_wall_ms: None,
        mtrt_h: Some(MeanStd::of(seeds.iter().map(|r| r.train_wall_s / 3600.0))),
        outcomes: pct(&|r| &r.float),
    }];
    if !seeds.is_empty() && seeds.iter().all(|r| r.chip.is_some()) {
        fn chip(r: &BaselineSeed) -> &SpikingChipOutcome {
            r.chip.as_ref().expect("checked above")
        }
        let c = |g: &dyn Fn(&ChipStats) -> f64| {
            MeanStd::of(seeds.iter().map(|r| g(chip(r).eval.chip.as_ref().expect("chip evaluations carry chip stats"))))
        };
        rows.push(Row {
            method: "PopSAN chip (simulated Loihi)".into(),
            hardware: format!("simulated Loihi 1, {profile} energy"),
            epi_j: Some(c(&|c| c.energy_j.total)),
            mint_ms: c(&|c| 1e3 * c.chip_time_s),
            sim_wall_ms: Some(c(&|c| 1e3 * c.wall_time_s)),
            mtrt_h: None,
            outcomes: pct(&|r| &chip(r).eval),
        });
    }
    BaselineReport { method: method.name(), seeds, rows }
}

/// A mean and standard deviation over seeds (population std; 0 for one seed).
#[derive(Clone, Copy, Debug, Serialize)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Standard deviation over seeds.
    pub std: f64,
}

impl MeanStd {
    /// The mean and population standard deviation of `values` (0 and 0 for none).
    pub fn of(values: impl IntoIterator<Item = f64>) -> MeanStd {
        let v: Vec<f64> = values.into_iter().collect();
        let n = v.len().max(1) as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        MeanStd { mean, std: var.sqrt() }
    }
}

/// One row of the table (ours).
#[derive(Serialize)]
pub struct Row {
    /// Row label.
    pub method: String,
    /// Where it ran.
    pub hardware: String,
    /// Energy per inference, joules (chip rows only).
    pub epi_j: Option<MeanStd>,
    /// Mean inference time, ms: the chip's estimated time for chip rows, the interpreter's
    /// wall time for the float row.
    pub mint_ms: MeanStd,
    /// The simulator's wall time per inference on this machine, ms (chip rows).
    pub sim_wall_ms: Option<MeanStd>,
    /// Mean training time, hours (float row).
    pub mtrt_h: Option<MeanStd>,
    /// Outcome name to percentage of episodes.
    pub outcomes: Vec<(&'static str, MeanStd)>,
}

/// Our rows of one scenario's table.
#[derive(Serialize)]
pub struct Rows {
    /// The float policy.
    pub float: Row,
    /// The headline chip row: host spike input, the compiler's default.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chip_spike: Option<Row>,
    /// The chip with bias input.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chip_bias: Option<Row>,
    /// The chip with on-chip rate-encoded input.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chip_rate: Option<Row>,
}

impl Rows {
    /// The rows in table order (those the sweep evaluated).
    pub fn in_order(&self) -> Vec<(&'static str, &Row)> {
        let chips =
            [("chip spike-in", &self.chip_spike), ("chip bias-in", &self.chip_bias), ("chip rate-in", &self.chip_rate)];
        let chips = chips.into_iter().filter_map(|(label, r)| Some((label, r.as_ref()?)));
        std::iter::once(("float", &self.float)).chain(chips).collect()
    }
}

impl Row {
    /// The mean percentage of episodes that ended in `outcome`.
    pub fn mean_pct(&self, outcome: &str) -> f64 {
        self.outcomes.iter().find(|(n, _)| *n == outcome).map_or(0.0, |(_, m)| m.mean)
    }
}

/// One point of the T sweep.
#[derive(Serialize)]
pub struct SweepPoint {
    /// Time steps per inference.
    pub timesteps: u32,
    /// Input encoding.
    pub encoding: &'static str,
    /// Success percentage.
    pub success_pct: f64,
    /// Mean estimated chip time per inference, ms.
    pub chip_ms: f64,
    /// Mean simulator wall time per inference, ms.
    pub sim_wall_ms: f64,
    /// Mean energy per inference, joules.
    pub energy_j: f64,
}

/// A row of the paper's Table I (METHOD.md §7), for comparison.
#[derive(Serialize)]
pub struct PaperRow {
    /// Row label.
    pub method: &'static str,
    /// Where it ran.
    pub hardware: &'static str,
    /// EpI, J per inference.
    pub epi_j: f64,
    /// MInT, ms.
    pub mint_ms: f64,
    /// MTrT, hours.
    pub mtrt_h: Option<f64>,
    /// Outcome percentages by our outcome names; the paper does not break parking's rest down.
    pub outcomes: Vec<(&'static str, f64)>,
}

/// Everything measured for one scenario.
#[derive(Serialize)]
pub struct ScenarioReport {
    /// The scenario.
    pub scenario: &'static str,
    /// The name of the success outcome.
    pub success: &'static str,
    /// Every outcome, in table order.
    pub outcome_names: Vec<&'static str>,
    /// Training steps per run.
    pub train_steps: u64,
    /// Per seed.
    pub seeds: Vec<SeedResult>,
    /// Our rows.
    pub rows: Rows,
    /// The paper's rows (S2Act's, then the baselines').
    pub paper: Vec<PaperRow>,
    /// The baselines the sweep trained, in table order.
    pub baselines: Vec<BaselineReport>,
    /// Success of the headline chip row (host spike input, the default) minus the float row,
    /// percentage points (mean over seeds).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chip_minus_float_pp: Option<f64>,
    /// The same for the bias-input chip row.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chip_bias_minus_float_pp: Option<f64>,
    /// The same for the rate-input chip row.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chip_rate_minus_float_pp: Option<f64>,
    /// The T sweep (first seed's actor).
    pub sweep: Vec<SweepPoint>,
    /// Plots written, relative to the report directory.
    pub plots: Vec<String>,
}

/// `report.json`.
#[derive(Serialize)]
pub struct Report {
    /// s2act version.
    pub version: &'static str,
    /// The settings.
    pub settings: Settings,
    /// Logical CPUs of this machine.
    pub cpus: usize,
    /// Per scenario.
    pub scenarios: Vec<ScenarioReport>,
    /// Wall time of the whole command, seconds.
    pub wall_time_s: f64,
    /// The targets of issue 8, checked.
    pub targets: Vec<Target>,
    /// Plots not per scenario.
    pub plots: Vec<String>,
}

/// A target and whether it was met.
#[derive(Serialize)]
pub struct Target {
    /// What is asked.
    pub target: String,
    /// What was measured.
    pub measured: String,
    /// Met or not.
    pub met: bool,
}

/// The table rows of a scenario: means and standard deviations over its seeds.
pub fn summary_rows(seeds: &[SeedResult], names: &[&'static str], profile: &str) -> Rows {
    let pct = |f: &dyn Fn(&SeedResult) -> &EvalReport| -> Vec<(&'static str, MeanStd)> {
        names.iter().map(|&n| (n, MeanStd::of(seeds.iter().map(|r| 100.0 * f(r).stats.outcomes[n])))).collect()
    };
    let chip_row = |method: &str, f: &dyn Fn(&SeedResult) -> Option<&ChipResult>| {
        if seeds.is_empty() || !seeds.iter().all(|r| f(r).is_some()) {
            return None;
        }
        let c = |g: &dyn Fn(&ChipStats) -> f64| {
            MeanStd::of(seeds.iter().map(|r| {
                g(f(r).expect("checked above").eval.chip.as_ref().expect("chip evaluations carry chip stats"))
            }))
        };
        Some(Row {
            method: method.to_string(),
            hardware: format!("simulated Loihi 1, {profile} energy"),
            epi_j: Some(c(&|c| c.energy_j.total)),
            mint_ms: c(&|c| 1e3 * c.chip_time_s),
            sim_wall_ms: Some(c(&|c| 1e3 * c.wall_time_s)),
            mtrt_h: None,
            outcomes: pct(&|r| &f(r).expect("checked above").eval),
        })
    };
    Rows {
        float: Row {
            method: "S2Act float".into(),
            hardware: "CPU (reference interpreter)".into(),
            epi_j: None,
            mint_ms: MeanStd::of(seeds.iter().map(|r| r.float.stats.mean_inference_ms)),
            sim_wall_ms: None,
            mtrt_h: Some(MeanStd::of(seeds.iter().map(|r| r.train_wall_s / 3600.0))),
            outcomes: pct(&|r| &r.float),
        },
        chip_spike: chip_row("S2Act chip (simulated Loihi)", &|r| r.chip_spike.as_ref()),
        chip_bias: chip_row("S2Act chip, bias input", &|r| r.chip_bias.as_ref()),
        chip_rate: chip_row("S2Act chip, on-chip rate input", &|r| r.chip_rate.as_ref()),
    }
}

/// The targets of the reproduction, checked against what was measured.
pub fn targets(reports: &[ScenarioReport], t: u32, sweep_episodes: u64) -> Vec<Target> {
    let mut v = Vec::new();
    for r in reports {
        // The default encoding (host spike input) is what a user gets, so it is what the
        // target judges; the other two are printed beside it.
        if let Some(gap) = r.chip_minus_float_pp {
            let others: String =
                [("bias input", r.chip_bias_minus_float_pp), ("on-chip rate input", r.chip_rate_minus_float_pp)]
                    .into_iter()
                    .filter_map(|(what, g)| Some(format!(", {:+.1} with {what}", g?)))
                    .collect();
            v.push(Target {
                target: format!(
                    "{}: chip within 2 points of float with the default (host spike) input ({}, T = {t})",
                    r.scenario, r.success
                ),
                measured: format!("{gap:+.1} points with spike input{others}"),
                met: gap >= -2.0,
            });
        }
        for encoding in ["rate", "bias", "spike"] {
            // The target covers T from 32 up: below, the window is too short for any rate code.
            let points: Vec<&SweepPoint> =
                r.sweep.iter().filter(|p| p.encoding == encoding && p.timesteps >= 32).collect();
            if points.len() < 2 {
                continue;
            }
            // A step down counts as a fall when it exceeds twice the episodes' own noise (the
            // standard error of the difference of two success fractions).
            let n = sweep_episodes as f64;
            let (mut worst, mut noise) = (0.0f64, 0.0f64);
            let mut fell = false;
            for w in points.windows(2) {
                let (a, b) = (w[0].success_pct / 100.0, w[1].success_pct / 100.0);
                let sigma = 100.0 * ((a * (1.0 - a) + b * (1.0 - b)) / n).sqrt();
                let down = w[0].success_pct - w[1].success_pct;
                if down > worst {
                    (worst, noise) = (down, 2.0 * sigma);
                }
                fell |= down > 2.0 * sigma;
            }
            let series: Vec<String> = points.iter().map(|p| format!("{:.1}", p.success_pct)).collect();
            v.push(Target {
                target: format!("{}: {encoding} input success does not fall as T grows from 32", r.scenario),
                measured: format!(
                    "T = {}: {} % (largest step down {worst:.1} points; twice the episode noise there {noise:.1})",
                    points.iter().map(|p| p.timesteps.to_string()).collect::<Vec<_>>().join("/"),
                    series.join(" / "),
                ),
                met: !fell,
            });
        }
        baseline_targets(r, &mut v);
        let wall = |row: &Row| row.sim_wall_ms.map_or(f64::NAN, |m| m.mean);
        let rows = &r.rows;
        let chips = [
            ("spike input", &rows.chip_spike),
            ("bias input", &rows.chip_bias),
            ("on-chip rate input", &rows.chip_rate),
        ];
        // "0.0123 ms with spike input, 0.0100 with bias input, …": the unit once, on the first.
        let measured: Vec<String> = chips
            .iter()
            .filter_map(|(what, row)| Some((what, wall(row.as_ref()?))))
            .enumerate()
            .map(|(i, (what, ms))| format!("{ms:.4}{} with {what}", if i == 0 { " ms" } else { "" }))
            .collect();
        // The headline row is judged; without it (a sweep of other encodings), the fastest.
        let judged = rows
            .chip_spike
            .as_ref()
            .map(wall)
            .or_else(|| chips.iter().filter_map(|(_, row)| row.as_ref().map(wall)).reduce(f64::min));
        if let Some(judged) = judged {
            v.push(Target {
                target: format!("{}: simulator wall time under 0.1 ms per inference (T = {t})", r.scenario),
                measured: measured.join(", "),
                met: judged < 0.1,
            });
        }
    }
    v
}

/// Issue 15's targets for one scenario's baselines: each reaches the paper's success for it;
/// S2Act trains fastest and is the cheapest on the chip of the chip-capable methods; PopSAN on
/// the chip takes its float model's actions.
fn baseline_targets(r: &ScenarioReport, v: &mut Vec<Target>) {
    let paper = |label: &str| r.paper.iter().find(|p| p.method.starts_with(label));
    for b in &r.baselines {
        let label = match b.method {
            "popsan" => "PopSAN",
            "rsnn" => "RSNN",
            "hybrid-snn" => "Hybrid SNN",
            _ => continue,
        };
        let Some(p) = paper(label) else { continue };
        let want = p.outcomes.iter().find(|(n, _)| *n == r.success).map_or(0.0, |(_, x)| *x);
        let ours: Vec<String> =
            b.rows.iter().map(|row| format!("{:.1} % ({})", row.mean_pct(r.success), row.method)).collect();
        let best = b.rows.iter().map(|row| row.mean_pct(r.success)).fold(f64::NEG_INFINITY, f64::max);
        v.push(Target {
            target: format!("{}: {label} reaches the paper's {} ({want:.1} %)", r.scenario, r.success),
            measured: ours.join(", "),
            met: best >= want,
        });
        if let Some(agree) =
            b.seeds.iter().map(|s| s.chip.as_ref().and_then(|c| c.agreement)).collect::<Option<Vec<f64>>>()
        {
            let worst = agree.iter().copied().fold(f64::INFINITY, f64::min);
            let all: Vec<String> = agree.iter().map(|a| format!("{:.1} %", 100.0 * a)).collect();
            v.push(Target {
                target: format!(
                    "{}: PopSAN on the chip takes its spiking float model's action on ≥ 99 % of calibration observations",
                    r.scenario
                ),
                measured: format!("{} (per seed)", all.join(", ")),
                met: worst >= 0.99,
            });
        }
    }
    let s2act_train = r.rows.float.mtrt_h.map(|m| m.mean);
    let s2act_epi = r.rows.chip_spike.as_ref().and_then(|row| row.epi_j).map(|m| m.mean);
    if let Some(popsan) = r.baselines.iter().find(|b| b.method == "popsan") {
        let p_train = popsan.rows[0].mtrt_h.map(|m| m.mean);
        if let (Some(a), Some(b)) = (s2act_train, p_train) {
            v.push(Target {
                target: format!(
                    "{}: S2Act trains faster than PopSAN, the other chip-capable method (MTrT)",
                    r.scenario
                ),
                measured: format!("S2Act {:.1} s, PopSAN {:.1} s", 3600.0 * a, 3600.0 * b),
                met: a <= b,
            });
        }
        let p_epi = popsan.rows.get(1).and_then(|row| row.epi_j).map(|m| m.mean);
        if let (Some(a), Some(b)) = (s2act_epi, p_epi) {
            v.push(Target {
                target: format!("{}: S2Act is cheaper per inference on the chip than PopSAN (EpI)", r.scenario),
                measured: format!("S2Act {a:.2e} J, PopSAN {b:.2e} J"),
                met: a <= b,
            });
        }
    }
}
