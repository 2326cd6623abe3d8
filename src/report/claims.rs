//! The qualitative claims the report makes, each checked on the numbers (on every seed), so the
//! text cannot claim what the sessions do not show: `report.md` prints each with whether it
//! holds, and the tests check the ones a `--quick` run must reproduce.

use super::results::{Claim, Cycles, Results, TorqueRow};

fn row<'a>(r: &'a Results, id: &str) -> Option<&'a TorqueRow> {
    r.table3.iter().find(|x| x.id == id)
}

/// Every seed's value of `a` below `b`'s.
fn below(a: &[f64], b: &[f64]) -> bool {
    !a.is_empty() && a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x < y)
}

/// `a` below `b` in the transition cycles, max and mean, every seed.
fn transitions_below(a: &Cycles, b: &Cycles) -> bool {
    below(&a.cycle5.max.values, &b.cycle5.max.values)
        && below(&a.cycle5.mean.values, &b.cycle5.mean.values)
        && below(&a.cycle9.max.values, &b.cycle9.max.values)
        && below(&a.cycle9.mean.values, &b.cycle9.mean.values)
}

fn claim(id: &str, text: &str, holds: bool) -> Claim {
    Claim {
        id: id.into(),
        text: text.into(),
        holds,
        averaged: false,
    }
}

/// The tolerance of "as low as": the transfer claim's `after` ≤ (1 + this) × `alone`. Two
/// learning runs of one pilot from different seeds end at Θ whose strap torque differs by
/// 14–34 % (SD over seeds, docs/learning.md), so the claim is judged on the mean over seeds.
pub const PLATEAU_TOLERANCE: f64 = 0.10;

/// The claims, in report order.
pub fn check(r: &Results) -> Vec<Claim> {
    let mut out = Vec::new();
    let (Some(dmp), Some(fb)) = (row(r, "dmp"), row(r, "feedback")) else {
        return out;
    };
    for (id, text) in [
        (
            "ccp-lag",
            "CCP with lag-matched coupling and the hand-set Θ",
        ),
        ("learned", "CCP with the Θ learned online"),
        ("replayed", "CCP with the Θ learned by replay"),
        ("ccp", "CCP with the paper's coupling and the hand-set Θ"),
    ] {
        if let Some(c) = row(r, id) {
            out.push(claim(
                &format!("{id}-below-dmp"),
                &format!("{text} has a lower physical interaction torque than DMP-HIL in cycles 5 and 9 (max and mean)"),
                transitions_below(&c.physical, &dmp.physical),
            ));
            out.push(claim(
                &format!("{id}-below-dmp-eq6"),
                &format!(
                    "{text} has a lower eq (6) value than DMP-HIL in cycles 5 and 9 (max and mean)"
                ),
                transitions_below(&c.eq6, &dmp.eq6),
            ));
        }
    }
    if let Some(c) = row(r, "ccp") {
        out.push(claim(
            "ccp-above-dmp-steady",
            "CCP with the paper's coupling has a higher mean physical torque than DMP-HIL in the steady cycles (it couples to where the pilot was 25 ms ago)",
            below(&dmp.physical.steady.mean.values, &c.physical.steady.mean.values),
        ));
    }
    if let Some(c) = row(r, "ccp-lag") {
        out.push(claim(
            "ccp-lag-below-feedback-steady",
            "CCP with lag-matched coupling has a lower mean physical torque than feedback in the steady cycles",
            below(&c.physical.steady.mean.values, &fb.physical.steady.mean.values),
        ));
        out.push(claim(
            "ccp-lag-below-feedback-transitions",
            "CCP with lag-matched coupling has a lower physical torque than feedback in cycles 5 and 9 (max and mean)",
            transitions_below(&c.physical, &fb.physical),
        ));
    }
    out.push(claim(
        "feedback-below-dmp",
        "feedback has a lower physical torque than DMP-HIL in cycles 5 and 9 (max and mean)",
        transitions_below(&fb.physical, &dmp.physical),
    ));
    let irr = |id: &str| r.fig6.rows.iter().find(|x| x.id == id);
    if let (Some(d), Some(l)) = (irr("dmp"), irr("learned")) {
        out.push(claim(
            "irregular-learned-below-dmp",
            "on the irregular walk, CCP with the Θ learned online has a lower mean physical torque than DMP-HIL",
            below(&l.mean_nm.values, &d.mean_nm.values),
        ));
    }
    out.push(claim(
        "knee-learning-lowers-r",
        "online learning on the knee ends with a lower R than its first evaluation",
        !r.fig3.is_empty()
            && r.fig3
                .iter()
                .all(|c| match (c.points.first(), c.points.last()) {
                    (Some(a), Some(b)) => b[1] < a[1],
                    _ => false,
                }),
    ));
    out.push(claim(
        "hualex-learning-without-safe-stop",
        "no learning run on the exoskeleton ends in the safe state",
        r.fig8.iter().all(|c| c.safe_stop.is_none()),
    ));
    // Table V's row of a pilot, joint and controller, and a test over B and C × both joints.
    let tracking = |p: &str, j: &str, c: &str| {
        r.table5
            .iter()
            .find(|x| x.pilot == p && x.joint == j && x.controller == c)
    };
    let every_row = |f: &dyn Fn(&str, &str) -> bool| {
        ["B", "C"]
            .iter()
            .all(|p| super::results::HUALEX_JOINTS.iter().all(|j| f(p, j)))
    };
    let nmse = |p: &str, j: &str, c: &str| {
        tracking(p, j, c)
            .map(|x| x.nmse.values.clone())
            .unwrap_or_default()
    };
    out.push(claim(
        "hualex-after-below-before",
        "on pilots B and C, the trajectory nMSE of the right knee and hip is lower after learning than before (with the previous pilot's Θ)",
        every_row(&|p, j| below(&nmse(p, j, "after"), &nmse(p, j, "before"))),
    ));
    out.push(claim(
        "hualex-after-below-dmp",
        "on pilots B and C, the trajectory nMSE of the right knee and hip after learning is lower than DMP-HIL's",
        every_row(&|p, j| below(&nmse(p, j, "after"), &nmse(p, j, "dmp"))),
    ));
    // Fig. 8: from the previous pilot's Θ, 50 cycles reach what 130 from Θ = 0 reach.
    let torque = |p: &str, j: &str, c: &str| tracking(p, j, c).map(|x| x.mean_nm.mean);
    let at_plateau = every_row(
        &|p, j| match (torque(p, j, "after"), torque(p, j, "alone")) {
            (Some(a), Some(b)) => a <= (1.0 + PLATEAU_TOLERANCE) * b,
            _ => false,
        },
    );
    out.push(Claim {
        averaged: true,
        ..claim(
            "hualex-transfer-at-plateau",
            &format!("on pilots B and C, the right knee and hip have a mean physical torque after 50 cycles of learning from the previous pilot's Θ at most {:.2} × that after 130 cycles of learning alone from Θ = 0", 1.0 + PLATEAU_TOLERANCE),
            at_plateau,
        )
    });
    out
}
