//! The paper's numbers (METHOD.md §7, Table I), printed beside ours.

use s2act_envs::Scenario;

use super::report::PaperRow;

/// METHOD.md §7 (the paper's Table I): the S2Act rows, then PopSAN's, RSNN's and Hybrid SNN's.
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
            row("PopSAN (paper)", "GPU", 1.042, 141.6, Some(8.3), ctf([67.7, 24.2, 0.3, 7.8])),
            row("RSNN (paper)", "CPU", 0.468, 57.8, Some(12.1), ctf([4.2, 17.3, 0.1, 78.4])),
            row("Hybrid SNN (paper)", "CPU", 0.066, 9.2, Some(27.3), ctf([0.3, 17.1, 0.8, 81.8])),
        ],
        Scenario::Ctf2v2 => vec![
            row("Simulated S2Act (paper)", "GPU", 0.093, 7.2, Some(5.0), ctf([34.0, 65.0, 0.0, 1.0])),
            row("S2Act (paper)", "Loihi", 0.037, 29.0, None, ctf([29.4, 61.6, 0.0, 9.0])),
            row("PopSAN (paper)", "GPU", 1.415, 188.1, Some(15.7), ctf([21.2, 62.5, 0.0, 16.3])),
            row("RSNN (paper)", "CPU", 0.562, 71.2, Some(20.6), ctf([0.0, 12.3, 0.0, 87.7])),
            row("Hybrid SNN (paper)", "CPU", 0.073, 9.8, Some(34.8), ctf([0.0, 10.9, 0.0, 89.1])),
        ],
        Scenario::Parking => vec![
            row("Simulated S2Act (paper)", "GPU", 0.012, 1.4, Some(4.9), vec![("success", 43.0), ("crash", 11.0)]),
            row("S2Act (paper)", "Loihi", 0.033, 26.0, None, vec![("success", 39.1), ("crash", 14.4)]),
            row("PopSAN (paper)", "GPU", 0.201, 24.1, Some(16.6), vec![("success", 40.4), ("crash", 11.9)]),
            row("RSNN (paper)", "CPU", 0.320, 41.4, Some(19.4), vec![("success", 0.0), ("crash", 22.7)]),
            row("Hybrid SNN (paper)", "CPU", 0.03, 2.3, Some(34.9), vec![("success", 0.0), ("crash", 21.4)]),
        ],
    }
}
