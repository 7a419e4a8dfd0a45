//! The paper's numbers (METHOD.md §7, Table I), printed beside ours.

use s2act_envs::Scenario;

use super::report::PaperRow;

/// METHOD.md §7 (the paper's Table I), S2Act rows.
pub fn paper_rows(scenario: Scenario) -> Vec<PaperRow> {
    let ctf = |v: [f64; 4]| vec![("flag_capture", v[0]), ("defeated", v[1]), ("lost_flag", v[2]), ("time_up", v[3])];
    let row = |method, hardware, epi_j, mint_ms, mtrt_h, outcomes| PaperRow {
        method,
        hardware,
        epi_j,
        mint_ms,
        mtrt_h,
        outcomes,
    };
    match scenario {
        Scenario::Ctf1v1 => vec![
            row("Simulated S2Act (paper)", "GPU", 0.079, 6.7, Some(2.4), ctf([78.1, 20.8, 0.4, 0.7])),
            row("S2Act (paper)", "Loihi", 0.033, 27.0, None, ctf([72.6, 26.4, 0.4, 0.6])),
        ],
        Scenario::Ctf2v2 => vec![
            row("Simulated S2Act (paper)", "GPU", 0.093, 7.2, Some(5.0), ctf([34.0, 65.0, 0.0, 1.0])),
            row("S2Act (paper)", "Loihi", 0.037, 29.0, None, ctf([29.4, 61.6, 0.0, 9.0])),
        ],
        Scenario::Parking => vec![
            row("Simulated S2Act (paper)", "GPU", 0.012, 1.4, Some(4.9), vec![("success", 43.0), ("crash", 11.0)]),
            row("S2Act (paper)", "Loihi", 0.033, 26.0, None, vec![("success", 39.1), ("crash", 14.4)]),
        ],
    }
}
