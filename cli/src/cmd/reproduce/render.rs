//! Rendering of `s2act reproduce`'s report: `report.md`, the terminal tables and the plots.

use std::path::Path;

use anyhow::{Context, Result};

use super::report::{MeanStd, Report, Row, ScenarioReport, SweepPoint};
use crate::plot::{BarGroup, LineChart, Series, StackedBar, line_chart};
use s2act_compiler::quantize::InputEncoding;
use s2act_trainer::run::IterationMetrics;

/// Our rows in table order: S2Act's, then each baseline's, with short labels for plots.
pub fn all_rows(r: &ScenarioReport) -> Vec<(String, &Row)> {
    let mut rows: Vec<(String, &Row)> = r.rows.in_order().into_iter().map(|(l, row)| (l.to_string(), row)).collect();
    for b in &r.baselines {
        for (i, row) in b.rows.iter().enumerate() {
            rows.push((if i == 0 { b.method.to_string() } else { format!("{} chip", b.method) }, row));
        }
    }
    rows
}

/// One scenario's stacked outcome bars: our rows, then the paper's.
pub fn outcome_group(r: &ScenarioReport) -> BarGroup {
    let mut bars: Vec<StackedBar> = all_rows(r)
        .into_iter()
        .map(|(label, row)| StackedBar {
            label: label.to_string(),
            parts: r
                .outcome_names
                .iter()
                .map(|n| row.outcomes.iter().find(|(m, _)| m == n).map(|(_, v)| v.mean))
                .collect(),
        })
        .collect();
    for p in &r.paper {
        let parts = r.outcome_names.iter().map(|n| p.outcomes.iter().find(|(m, _)| m == n).map(|(_, v)| *v)).collect();
        let label = format!("paper {} {}", p.method.trim_end_matches(" (paper)"), p.hardware);
        bars.push(StackedBar { label, parts });
    }
    BarGroup {
        title: r.scenario.to_string(),
        categories: r.outcome_names.iter().map(|n| n.replace('_', " ")).collect(),
        bars,
    }
}

/// One quantity of a training curve, per iteration.
type Metric<'a> = &'a dyn Fn(&IterationMetrics) -> Option<f64>;

/// Training curves (mean ± one std over seeds, as the paper's Figure 5) and the sweep plots.
pub fn scenario_plots(out: &Path, r: &ScenarioReport) -> Result<Vec<String>> {
    let mut written = Vec::new();
    // One curve per method (mean ± one std over its seeds), S2Act first.
    let mut runs: Vec<(&str, Vec<&[IterationMetrics]>)> =
        vec![("s2act", r.seeds.iter().map(|s| s.metrics.as_slice()).collect())];
    for b in &r.baselines {
        runs.push((b.method, b.seeds.iter().map(|s| s.metrics.as_slice()).collect()));
    }
    let band = |name: &str, seeds: &[&[IterationMetrics]], f: &dyn Fn(&IterationMetrics) -> Option<f64>| -> Series {
        let n_iter = seeds.iter().map(|m| m.len()).min().unwrap_or(0);
        let mut points = Vec::new();
        let mut band = Vec::new();
        for i in 0..n_iter {
            let vals: Vec<f64> = seeds.iter().filter_map(|m| f(&m[i])).collect();
            if vals.len() == seeds.len() {
                let x = seeds[0][i].env_steps as f64;
                let m = MeanStd::of(vals);
                points.push((x, m.mean));
                band.push((x, m.mean - m.std, m.mean + m.std));
            }
        }
        let name = format!("{name}, mean over {} seed(s), ± 1 std", seeds.len());
        Series { name, points, band: Some(band) }
    };
    let curves: [(&str, &str, Metric); 2] = [
        ("return", "mean episodic return", &|m| m.mean_return),
        ("success", "success % (last 100 training episodes)", &|m| m.recent_success.map(|v| 100.0 * v)),
    ];
    for (key, y_label, f) in curves {
        let series: Vec<Series> = runs.iter().map(|(name, seeds)| band(name, seeds, f)).collect();
        let file = format!("training-{key}-{}.png", r.scenario);
        let title = format!("{}: training, {y_label}", r.scenario);
        let chart = LineChart { title: &title, x_label: "environment steps", y_label, log_x: false };
        line_chart(&out.join(&file), &chart, &series)?;
        written.push(file);
    }
    if let Some(first) = r.seeds.first() {
        for (name, chip) in first.chips() {
            // The chip's task drew the scatter (it had the held-out values); it is copied here.
            let Some(plot) = &chip.fidelity_plot else { continue };
            let file = format!("fidelity-{}-{name}.png", r.scenario);
            std::fs::copy(plot, out.join(&file))
                .with_context(|| format!("copying {} to {}", plot.display(), out.join(&file).display()))?;
            written.push(file);
        }
    }
    if !r.sweep.is_empty() {
        let float_success = r.seeds[0].float.stats.outcomes[r.success] * 100.0;
        let series_of = |f: &dyn Fn(&SweepPoint) -> f64, what: &str| -> Vec<Series> {
            InputEncoding::ALL
                .iter()
                .map(|enc| Series {
                    name: format!("{what}, {enc} input"),
                    points: r
                        .sweep
                        .iter()
                        .filter(|p| p.encoding == enc.name())
                        .map(|p| (f64::from(p.timesteps), f(p)))
                        .collect(),
                    band: None,
                })
                .collect()
        };
        let mut success = series_of(&|p| p.success_pct, "chip");
        let ts: Vec<f64> = r.sweep.iter().map(|p| f64::from(p.timesteps)).collect();
        let (t0, t1) = ts.iter().fold((f64::INFINITY, 0.0f64), |(a, b), &t| (a.min(t), b.max(t)));
        success.push(Series {
            name: "float policy".into(),
            points: vec![(t0, float_success), (t1, float_success)],
            band: None,
        });
        let file = format!("sweep-success-{}.png", r.scenario);
        let title = format!("{}: {} vs T (seed {} actor)", r.scenario, r.success.replace('_', " "), r.seeds[0].seed);
        let chart =
            LineChart { title: &title, x_label: "time steps per inference T", y_label: "success %", log_x: true };
        line_chart(&out.join(&file), &chart, &success)?;
        written.push(file);
        let mut latency = series_of(&|p| p.chip_ms, "chip time (estimated)");
        latency.extend(series_of(&|p| p.sim_wall_ms, "simulator wall time"));
        let file = format!("sweep-latency-{}.png", r.scenario);
        let title = format!("{}: time per inference vs T", r.scenario);
        let chart = LineChart {
            title: &title,
            x_label: "time steps per inference T",
            y_label: "ms per inference",
            log_x: true,
        };
        line_chart(&out.join(&file), &chart, &latency)?;
        written.push(file);
    }
    Ok(written)
}

fn fmt_ms(m: &MeanStd, digits: usize) -> String {
    if m.std > 0.0 { format!("{:.digits$} ± {:.digits$}", m.mean, m.std) } else { format!("{:.digits$}", m.mean) }
}

fn fmt_energy(m: &MeanStd) -> String {
    if m.std > 0.0 { format!("{:.2e} ± {:.1e}", m.mean, m.std) } else { format!("{:.2e}", m.mean) }
}

/// The table of one scenario, as Markdown.
fn scenario_table(r: &ScenarioReport) -> String {
    let mut s = String::new();
    let heads: Vec<String> = r.outcome_names.iter().map(|n| format!("{} %", n.replace('_', " "))).collect();
    s.push_str(&format!(
        "| Method | Hardware | EpI [J/inf] | MInT [ms] | simulator wall [ms/inf] | MTrT [h] | {} |\n",
        heads.join(" | ")
    ));
    s.push_str(&format!("|---|---|---|---|---|---|{}\n", "---|".repeat(heads.len())));
    for (_, row) in all_rows(r) {
        let outs: Vec<String> = row.outcomes.iter().map(|(_, m)| fmt_ms(m, 1)).collect();
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} |\n",
            row.method,
            row.hardware,
            row.epi_j.as_ref().map_or("–".into(), fmt_energy),
            fmt_ms(&row.mint_ms, 4),
            row.sim_wall_ms.as_ref().map_or("–".into(), |m| fmt_ms(m, 4)),
            row.mtrt_h.as_ref().map_or("–".into(), |m| fmt_ms(m, 3)),
            outs.join(" | ")
        ));
    }
    for p in &r.paper {
        let outs: Vec<String> = r
            .outcome_names
            .iter()
            .map(|n| p.outcomes.iter().find(|(m, _)| m == n).map_or("–".into(), |(_, v)| format!("{v:.1}")))
            .collect();
        s.push_str(&format!(
            "| {} | {} | {} | {} | – | {} | {} |\n",
            p.method,
            p.hardware,
            p.epi_j,
            p.mint_ms,
            p.mtrt_h.map_or("–".into(), |h| h.to_string()),
            outs.join(" | ")
        ));
    }
    s
}

/// "Chip minus float (success): +1.0 points (host spike input, the default), …", for the
/// encodings the sweep evaluated.
fn gaps_sentence(r: &ScenarioReport) -> String {
    let gaps = [
        (r.chip_minus_float_pp, "host spike input, the default"),
        (r.chip_bias_minus_float_pp, "bias input"),
        (r.chip_rate_minus_float_pp, "on-chip rate input"),
    ];
    let parts: Vec<String> =
        gaps.iter().filter_map(|(g, what)| Some(format!("{:+.1} points ({what})", (*g)?))).collect();
    format!("\nChip minus float ({}): {}. {} training steps per run.\n\n", r.success, parts.join(", "), r.train_steps)
}

/// Says how many runs this invocation found already trained, since its wall time then
/// covers evaluation only (each run's own training time is the MTrT column).
fn reused_note(rep: &Report) -> String {
    let seeds = rep.scenarios.iter().flat_map(|r| &r.seeds);
    let (total, reused) = seeds.fold((0, 0), |(t, r), s| (t + 1, r + usize::from(s.iterations_trained_now == 0)));
    match reused {
        0 => String::new(),
        r if r == total => format!(" (all {total} runs were already trained in `runs/` and reused)"),
        r => format!(" ({r} of {total} runs were already trained in `runs/` and reused)"),
    }
}

/// `report.md`.
pub fn markdown(rep: &Report) -> String {
    let st = &rep.settings;
    let mut s = String::new();
    s.push_str("# s2act reproduce: the S2Act paper's Table I on this machine\n\n");
    s.push_str(&format!(
        "s2act {}, {} CPU(s), {:.0} s for this invocation{}. Training: the reported configurations (`trainer/configs/`){}, seeds {:?}. \
         Evaluation: {} episodes per policy, environment seed {} (every policy meets the same episodes), greedy actions. \
         Chip: board {}, T = {} time steps per inference, energy profile {}, programs compiled with each run's \
         `calibration.json`.{}\n\n",
        rep.version,
        rep.cpus,
        rep.wall_time_s,
        reused_note(rep),
        st.steps.map_or(String::new(), |n| format!(" with {n} training steps per run")),
        st.seeds,
        st.episodes,
        st.eval_seed,
        st.board,
        st.timesteps,
        st.profile,
        if st.quick { " **This is the quick run** (`--quick`): short training, one seed, ctf-1v1." } else { "" }
    ));
    s.push_str(
        "Columns: **EpI** energy per inference on the simulated chip (dynamic + static over the inference's \
         modeled duration; not measured for the float row, where the paper used pyJoules on a GPU); **MInT** \
         mean inference time: the chip's estimated time per inference (LOIHI.md §9) for chip rows, the reference \
         interpreter's wall time per observation (batches of 16) for the float row; **simulator wall** the \
         bit-accurate simulator's wall time per inference here; **MTrT** training wall time. ± is one standard \
         deviation over seeds. Paper rows are METHOD.md §7 (Table I) for comparison; their EpI is a USB power \
         meter on the whole Kapoho Bay and their MInT includes host I/O, so they are not like for like.\n\n\
         Chip rows: **S2Act chip (simulated Loihi)** uses host spike input, the compiler's default and \
         nengo-loihi's path (the host turns each observation value into on/off spike trains by error diffusion \
         and sends them to the first layer's axons; every product is on the chip and the injected spikes are in \
         EpI); **bias input** has the host compute the first layer's input currents and write them as biases \
         (LOIHI.md §7.1, so those products are not on the chip or in EpI); **on-chip rate input** drives the \
         first layer from rate-encoded input compartments, whose reset to zero makes each value's rate a \
         staircase. Every chip program is calibrated in closed loop on the simulator \
         (each layer's rates fitted to the float activations on the run's calibration observations); the \
         per-seed table gives the chip's output gain (1 is exact) and relative RMSE on the fifth of them held \
         out, after and before that calibration, and `fidelity-*.png` plots chip against float.\n\n",
    );
    for r in &rep.scenarios {
        s.push_str(&format!("## {}\n\n", r.scenario));
        s.push_str(&scenario_table(r));
        s.push_str(&gaps_sentence(r));
        let names: Vec<&str> = r.seeds.first().map_or(Vec::new(), |x| x.chips().into_iter().map(|(n, _)| n).collect());
        let chip_heads: String = names.iter().map(|n| format!(" chip, {n} input |")).collect();
        let gain_heads: String =
            names
                .iter()
                .enumerate()
                .map(|(i, n)| {
                    if i == 0 { format!(" chip output gain, rel. RMSE, {n} input |") } else { format!(" {n} input |") }
                })
                .collect();
        s.push_str(&format!(
            "| seed | train [s] | train success (last 100) | float |{chip_heads} quantized output error ({}) |{gain_heads}\n|---|---|---|---|{}\n",
            names.join(" / "),
            "---|".repeat(2 * names.len() + 1)
        ));
        let chip_error = |c: &super::report::ChipResult| {
            let (b, a) = (c.calibration.before, c.calibration.after);
            format!("{:.3}, {:.3} (uncorrected {:.3}, {:.3})", a.gain, a.relative_rmse, b.gain, b.relative_rmse)
        };
        for x in &r.seeds {
            let chips = x.chips();
            let join = |f: &dyn Fn(&super::report::ChipResult) -> String, sep: &str| -> String {
                chips.iter().map(|(_, c)| f(c)).collect::<Vec<_>>().join(sep)
            };
            s.push_str(&format!(
                "| {} | {:.0} | {} | {:.1} % | {} | {} | {} |\n",
                x.seed,
                x.train_wall_s,
                x.final_train_success.map_or("–".into(), |v| format!("{:.0} %", 100.0 * v)),
                100.0 * x.float.stats.outcomes[r.success],
                join(&|c| format!("{:.1} %", 100.0 * c.eval.stats.outcomes[r.success]), " | "),
                join(&|c| format!("{:.2e}", c.quant_error), " / "),
                join(&chip_error, " | "),
            ));
        }
        for b in &r.baselines {
            s.push_str(&format!(
                "\n{} per seed:\n\n| seed | train [s] | train success (last 100) | float {} | chip {} | chip takes the float model's action |\n|---|---|---|---|---|---|\n",
                b.method, r.success, r.success
            ));
            for x in &b.seeds {
                let chip = x.chip.as_ref();
                s.push_str(&format!(
                    "| {} | {:.0} | {} | {:.1} % | {} | {} |\n",
                    x.seed,
                    x.train_wall_s,
                    x.final_train_success.map_or("–".into(), |v| format!("{:.0} %", 100.0 * v)),
                    100.0 * x.float.stats.outcomes[r.success],
                    chip.map_or("–".into(), |c| format!("{:.1} %", 100.0 * c.eval.stats.outcomes[r.success])),
                    chip.map_or("–".into(), |c| {
                        // A continuous head has no action to agree on: the values say it.
                        let on = match c.agreement {
                            Some(a) => format!("{:.1} % of", 100.0 * a),
                            None => "continuous actions; on".into(),
                        };
                        format!(
                            "{on} {} calibration observations (output gain {:.3}, rel. RMSE {:.3})",
                            c.observations, c.gain, c.relative_rmse
                        )
                    }),
                ));
            }
        }
        if !r.sweep.is_empty() {
            s.push_str(&format!(
                "\nT sweep (seed {} actor, {} episodes per point):\n\n| T | input | {} % | chip time [ms/inf] | simulator wall [ms/inf] | EpI [J/inf] |\n|---|---|---|---|---|---|\n",
                r.seeds[0].seed, st.sweep_episodes, r.success
            ));
            for p in &r.sweep {
                s.push_str(&format!(
                    "| {} | {} | {:.1} | {:.4} | {:.4} | {:.2e} |\n",
                    p.timesteps, p.encoding, p.success_pct, p.chip_ms, p.sim_wall_ms, p.energy_j
                ));
            }
        }
        s.push('\n');
        for p in &r.plots {
            s.push_str(&format!("![{p}]({p})\n"));
        }
        s.push('\n');
    }
    s.push_str("## Targets\n\n| target | measured | met |\n|---|---|---|\n");
    for t in &rep.targets {
        s.push_str(&format!("| {} | {} | {} |\n", t.target, t.measured, if t.met { "yes" } else { "**no**" }));
    }
    s.push('\n');
    for p in &rep.plots {
        s.push_str(&format!("![{p}]({p})\n"));
    }
    s
}

/// The tables for the terminal: the Markdown tables without the prose.
pub fn tables(rep: &Report) -> String {
    let mut s = String::new();
    for r in &rep.scenarios {
        s.push_str(&format!("\n{} ({} training steps, {} seed(s))\n", r.scenario, r.train_steps, r.seeds.len()));
        s.push_str(&scenario_table(r));
    }
    s.push('\n');
    for t in &rep.targets {
        s.push_str(&format!("[{}] {}: {}\n", if t.met { "met" } else { "NOT MET" }, t.target, t.measured));
    }
    s
}
