//! The paper's numbers, typed in from its text (`shared/paper/`, Sec. III), each with the table
//! or figure it comes from. Nothing of ours is here: every value of ours is computed from the
//! sessions.

/// Max and mean interaction force of a transition cycle, the paper's "N".
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// Maximum.
    pub max: f64,
    /// Mean.
    pub mean: f64,
}

/// Table III, "Interaction force of the transition gait cycles in single DOF simulation":
/// DMP-HIL, cycles 5 and 9.
pub const TABLE3_DMP: [Transition; 2] = [
    Transition {
        max: 3.04,
        mean: 2.54,
    },
    Transition {
        max: 4.63,
        mean: 3.18,
    },
];

/// Table III: CCP-HIL, cycles 5 and 9.
pub const TABLE3_CCP: [Transition; 2] = [
    Transition {
        max: 0.84,
        mean: 0.36,
    },
    Transition {
        max: 0.76,
        mean: 0.25,
    },
];

/// Fig. 6 caption: "The mean of the interaction torques during total six gait cycles is 0.24N"
/// (CCP-HIL, irregular movements; no DMP-HIL value is given).
pub const FIG6_CCP_MEAN: f64 = 0.24;

/// Table IV, "Optimal parameters in CCP of the HUALEX system in right knee joint" (its columns
/// give knee and hip): per pilot A, B, C, Θ = [c_k, c_d, k_p, k_d] of the knee and of the hip.
/// The table's column order is k_p, k_d, c_k, c_d; reordered here.
pub const TABLE4: [(&str, [f64; 4], [f64; 4]); 3] = [
    ("A", [3.04, 2.24, 1.16, 1.89], [3.88, 3.45, 0.98, 1.77]),
    ("B", [2.65, 2.03, 1.34, 1.34], [2.81, 4.55, 1.16, 2.75]),
    ("C", [2.62, 2.58, 1.45, 1.62], [3.24, 3.88, 1.87, 2.05]),
];

/// Table V, "Performances of CCP before and after learning on pilot B and C": nMSE of the
/// motion trajectories, (pilot, before, after). The joint is not named.
pub const TABLE5: [(&str, f64, f64); 2] = [("B", 0.115, 0.034), ("C", 0.095, 0.026)];

/// Sec. III-A3: R converges after about 100 gait cycles (20 updates) on the knee (Fig. 3).
pub const FIG3_CONVERGED_CYCLES: f64 = 100.0;

/// Sec. III-B3: pilot A needs "almost 130 gait cycles", B and C "less than 50" (Fig. 8).
pub const FIG8_CYCLES: [(&str, f64); 3] = [("A", 130.0), ("B", 50.0), ("C", 50.0)];

/// One row of Table II, "Values and meanings of parameters in CCP and the learning process".
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Parameter {
    /// Symbol as in the table.
    pub symbol: &'static str,
    /// The table's value.
    pub value: &'static str,
    /// The table's meaning.
    pub meaning: &'static str,
}

/// Table II, row by row, plus the HUALEX differences of Sec. III-B2 (η, N).
pub const TABLE2: [Parameter; 13] = [
    Parameter {
        symbol: "N",
        value: "25",
        meaning: "number of Gaussians in CCP",
    },
    Parameter {
        symbol: "τ",
        value: "1",
        meaning: "initial value of frequency of CCP",
    },
    Parameter {
        symbol: "α_z",
        value: "4",
        meaning: "dynamic parameter of CCP",
    },
    Parameter {
        symbol: "β_z",
        value: "1",
        meaning: "dynamic parameter of CCP",
    },
    Parameter {
        symbol: "α_x",
        value: "2",
        meaning: "oscillator parameter of CCP",
    },
    Parameter {
        symbol: "σ_i",
        value: "0.0386",
        meaning: "variance of Gaussians",
    },
    Parameter {
        symbol: "λ",
        value: "0.9",
        meaning: "discount factor of learning process",
    },
    Parameter {
        symbol: "T (ρ)",
        value: "50",
        meaning: "normalized time steps",
    },
    Parameter {
        symbol: "β_1",
        value: "1000",
        meaning: "parameter of reward function",
    },
    Parameter {
        symbol: "β_2",
        value: "500",
        meaning: "parameter of reward function",
    },
    Parameter {
        symbol: "K",
        value: "4",
        meaning: "number of noise gait cycles",
    },
    Parameter {
        symbol: "η",
        value: "10",
        meaning: "termination threshold R < η (Sec. III-B2, HUALEX)",
    },
    Parameter {
        symbol: "N (HUALEX)",
        value: "10",
        meaning: "number of Gaussians on HUALEX (Sec. III-B2)",
    },
];

/// The effective products [c_k k_p, c_k k_d, c_d k_p, c_d k_d] of Θ = [c_k, c_d, k_p, k_d]:
/// only these enter eqs (6)–(8).
pub fn products(t: [f64; 4]) -> [f64; 4] {
    [t[0] * t[2], t[0] * t[3], t[1] * t[2], t[1] * t[3]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_papers_ccp_over_dmp_ratios_are_those_the_readme_quotes() {
        let r: Vec<f64> = (0..2)
            .flat_map(|c| {
                [
                    TABLE3_CCP[c].max / TABLE3_DMP[c].max,
                    TABLE3_CCP[c].mean / TABLE3_DMP[c].mean,
                ]
            })
            .collect();
        let want = [0.276, 0.142, 0.164, 0.079];
        for (a, b) in r.iter().zip(want) {
            assert!((a - b).abs() < 1e-3, "{a} vs {b}");
        }
    }
}
