//! `hmas check`: validation, constraint (5), the dt bound, LMI (14) and the certificate γ*.

use crate::load;
use crate::sim::simulate;
use anyhow::{anyhow, bail, Result};
use hmas_model::lmi::{certificate, lmi_14, Certificate, Lmi14};
use hmas_model::stability::dt_bound;
use hmas_model::Model;
use std::path::Path;

/// Runs `hmas check FILE`: a scenario, or a sweep file (its base checked in full, every
/// point of its grid validated).
pub fn run(path: &Path) -> Result<()> {
    match load::input(path)? {
        load::Input::Scenario(model, _) => check(path, &model),
        load::Input::Sweep {
            base, rho, delta, ..
        } => {
            println!(
                "{}: a sweep of {} × {} = {} points (ρ × δ); every point is a valid scenario",
                path.display(),
                rho.len(),
                delta.len(),
                rho.len() * delta.len()
            );
            for r in &rho {
                for d in &delta {
                    base.with_avoidance(*r, *d)
                        .map_err(|e| anyhow!(e.in_file(&path.display().to_string())))?;
                }
            }
            println!("its base, {}:", base.name);
            check(path, &base)
        }
    }
}

/// Checks one scenario: what `hmas check` prints for it. A scenario whose run leaves the
/// finite numbers is an error, as it is for `hmas sim`.
fn check(path: &Path, model: &Model) -> Result<()> {
    let n = model.agents();
    let summary = simulate(model, true);
    if let Some(k) = summary.diverged_at {
        bail!(
            "{}: the state would leave the finite numbers at tick {k} (t = {} s): the scenario \
             diverges, so it is not valid to run (hmas sim stops there too)",
            path.display(),
            model.time(k)
        );
    }
    println!(
        "{}: valid — {} agents in {}D, dt = {}, {} ticks, {} formations, {} edges",
        path.display(),
        n,
        model.dim,
        model.dt,
        model.ticks,
        model.formations.len(),
        model.automaton.edges.len()
    );
    println!(
        "constraint (5): holds — L_a = {} > L_r = {} and φ(s) > 0 for all s ≥ 0 (φ(0) = {:.4})",
        model.law.l_a,
        model.law.l_r,
        model.law.phi0()
    );
    println!(
        "dt bound: dt = {} < largest stable dt = {:.6e}",
        model.dt,
        dt_bound(
            model.agents(),
            model.law.phi0(),
            &model.formations,
            &model.coupling.matrices
        )
    );
    let (phi_bar, gamma) = (summary.phi_bar.min(model.law.phi0()), summary.gamma);
    println!("measured on a full run: φ̄ = {phi_bar:.6e}, γ_T = {gamma:.6}");
    println!("{}", lmi_line(&lmi_14(model, phi_bar, gamma), gamma));
    match certificate(model, phi_bar) {
        Certificate::Gamma { gamma_star, mu } => {
            println!("certificate: γ* = {gamma_star:.6} (μ = {mu:.6}); measured γ_T = {gamma:.6} ≤ γ*: {}", gamma <= gamma_star)
        }
        Certificate::None(why) => println!("certificate: none — {why}"),
    }
    for w in model.warnings() {
        println!("warning: {w}");
    }
    Ok(())
}

/// What `hmas check` says of LMI (14) evaluated at the measured `gamma`: its largest eigenvalue
/// and its pair, or, where γ_T = ∞ leaves a block of (14) infinite, the largest eigenvalue of
/// its middle block, which γ does not enter and which bounds (14)'s from below; and why.
fn lmi_line(lmi: &Lmi14, gamma: f64) -> String {
    let pair = |i: usize, j: usize| format!("pair {}–{}", i + 1, j + 1);
    let Some((mi, mj, m)) = lmi.largest_middle() else {
        return format!("LMI (14): nothing to evaluate — {}", lmi.reason);
    };
    match lmi.largest() {
        Some((i, j, e)) if lmi.holds => {
            format!(
                "LMI (14): holds — largest eigenvalue {e:.6e} ({})",
                pair(i, j)
            )
        }
        Some((i, j, e)) => format!(
            "LMI (14): does not hold — largest eigenvalue {e:.6e} ({}) ≥ 0: {}",
            pair(i, j),
            lmi.reason
        ),
        None => format!(
            "LMI (14): does not hold for any γ — at γ_T = {gamma} its last block is not finite, \
             but its middle block, which γ does not enter, has largest eigenvalue {m:.6e} ({}) \
             ≥ 0, and (14)'s is at least that: {}",
            pair(mi, mj),
            lmi.reason
        ),
    }
}
