//! `kincal identifiability`: how many parameters the data identify, which ones to hold fixed,
//! and what the held ones cannot be told apart from (paper section 3, Tables I and II).

use std::fmt::Write as _;

use anyhow::Result;
use clap::Args;
use kincal::Problem;
use kincal::cell::predict::Observability;
use kincal::solve::identifiability::{self, Identifiability, IdentifiabilityOptions, PairingTable};
use serde::Serialize;

use super::inputs::{DataArgs, check_names, emit, emit_json, load_inputs, split_names};

/// Singular values listed at each end and on each side of the rank.
const SHOWN: usize = 4;

#[derive(Args)]
pub struct IdentifiabilityArgs {
    #[command(flatten)]
    data: DataArgs,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
    /// Also print the Table I style count for the first k chucks with the first m spheres.
    #[arg(long)]
    pairings: bool,
    /// Also count one length offset (mm) per ball-bar among the unknowns.
    #[arg(long)]
    identify_bar_offsets: bool,
    /// Parameters to hold fixed whatever the data say, comma-separated.
    #[arg(long, value_delimiter = ',')]
    fix: Vec<String>,
    /// Parameters to keep free in the held-fixed choice, comma-separated.
    #[arg(long, value_delimiter = ',')]
    free: Vec<String>,
    /// Relative singular value below which a direction counts as unidentified.
    // Written "1e-9", not clap's "0.000000001"; a test checks it is DEFAULT_RANK_TOLERANCE.
    #[arg(long, default_value = "1e-9")]
    rank_tolerance: f64,
}

#[derive(Serialize)]
struct IdentJson<'a> {
    analysis: &'a Identifiability,
    observability: &'a Observability,
    pairings: Option<&'a PairingTable>,
}

pub fn run(args: IdentifiabilityArgs) -> Result<()> {
    let inputs = load_inputs(&args.data)?;
    let fx = &inputs.fixture;
    let stations = super::inputs::build_stations(&inputs, &inputs.model)?;
    let problem = Problem {
        identify_bar_offsets: args.identify_bar_offsets,
        stations: stations.as_ref(),
        ..Problem::new(&inputs.model, &fx.fixture, &inputs.data, fx.sigmas)
    };
    let names: Vec<String> = (0..problem.n_params())
        .map(|i| problem.param_name(i))
        .collect();
    let fix = split_names(&args.fix);
    let free = split_names(&args.free);
    check_names("--fix", &fix, &names)?;
    check_names("--free", &free, &names)?;
    let opts = IdentifiabilityOptions {
        rank_tolerance: args.rank_tolerance,
        force_fixed: fix,
        force_free: free,
        ..IdentifiabilityOptions::default()
    };
    let a = identifiability::analyze(&problem, &problem.initial_params(), &opts)?;
    let table = if args.pairings {
        Some(identifiability::pairing_table(
            &inputs.model,
            &fx.fixture,
            &inputs.data,
            &opts,
        )?)
    } else {
        None
    };
    let obs = Observability::from_singular_values(&a.singular_values, a.rank);
    if args.json {
        return emit_json(
            "identifiability",
            &IdentJson {
                analysis: &a,
                observability: &obs,
                pairings: table.as_ref(),
            },
        );
    }

    emit(&report_text(
        &a,
        &obs,
        table.as_ref(),
        problem.identify_bar_offsets,
    )?)
}

/// The analysis as text; `identify_bar_offsets` says the bounds count the bars.
fn report_text(
    a: &Identifiability,
    obs: &Observability,
    table: Option<&PairingTable>,
    identify_bar_offsets: bool,
) -> Result<String> {
    let mut s = String::new();
    writeln!(
        s,
        "{} readings, {} residuals, {} unknowns",
        a.n_readings, a.n_residuals, a.n_params
    )?;
    writeln!(
        s,
        "identified: {} parameters (rank); the most end-point data can identify: {} (5 n_r + 3 n_p + 6{})",
        a.rank,
        a.max_identifiable,
        if identify_bar_offsets {
            " + bars used"
        } else {
            ""
        }
    )?;
    singular_values_text(&mut s, a)?;
    writeln!(
        s,
        "observability over the {} identified singular values: O1 (geometric mean) {:.4e}, O3 (smallest) {:.4e}, O4 (noise amplification) {:.4e}, O5 {:.4e}",
        obs.identified,
        obs.o1_geometric_mean,
        obs.o3_smallest,
        obs.o4_noise_amplification,
        obs.o5_harmonic
    )?;
    held_fixed_text(&mut s, a)?;
    if let Some(t) = table {
        writeln!(
            s,
            "\nparameters identified by the ball-bar readings of chucks 1..k with spheres 1..m (readings in brackets):"
        )?;
        let ns = t.counts.first().map_or(0, Vec::len);
        write!(s, "{:>8}", "k \\ m")?;
        for m in 1..=ns {
            write!(s, " {:>12}", m)?;
        }
        writeln!(s)?;
        for (k, row) in t.counts.iter().enumerate() {
            write!(s, "{:>8}", k + 1)?;
            for (m, count) in row.iter().enumerate() {
                write!(s, " {:>12}", format!("{count} ({})", t.readings[k][m]))?;
            }
            writeln!(s)?;
        }
    }
    Ok(s)
}

/// The largest singular values, those around the rank, the gap there and the condition number.
fn singular_values_text(s: &mut String, a: &Identifiability) -> std::fmt::Result {
    let sv = &a.singular_values;
    let fmt = |range: std::ops::Range<usize>| -> String {
        range
            .map(|k| format!("s{}={:.3e}", k + 1, sv[k]))
            .collect::<Vec<_>>()
            .join(" ")
    };
    writeln!(
        s,
        "singular values of the column-scaled Jacobian (relative tolerance {:e}):",
        a.rank_tolerance
    )?;
    writeln!(s, "  largest:        {}", fmt(0..SHOWN.min(sv.len())))?;
    if a.rank > 0 {
        let lo = a.rank.saturating_sub(SHOWN);
        let hi = (a.rank + SHOWN).min(sv.len());
        writeln!(s, "  last kept:      {}", fmt(lo..a.rank))?;
        if a.rank < sv.len() {
            writeln!(s, "  first dropped:  {}", fmt(a.rank..hi))?;
        }
    }
    match a.rank_gap {
        Some(g) => writeln!(
            s,
            "  gap at the rank: s{} / s{} = {g:.3e}",
            a.rank,
            a.rank + 1
        )?,
        None => writeln!(
            s,
            "  gap at the rank: none (no singular value beyond it, or it is 0)"
        )?,
    }
    if let Some(c) = a.condition_number {
        writeln!(s, "condition number of the free set (scaled): {c:.3e}")?;
    }
    Ok(())
}

/// The free set, the held-fixed set with what each cannot be told apart from, and the notes.
fn held_fixed_text(s: &mut String, a: &Identifiability) -> std::fmt::Result {
    writeln!(
        s,
        "\nfree ({}): {}",
        a.free.len(),
        a.free
            .iter()
            .map(|p| p.name.as_str())
            .collect::<Vec<_>>()
            .join(", ")
    )?;
    writeln!(
        s,
        "\nheld fixed ({}), and what each cannot be told apart from:",
        a.fixed.len()
    )?;
    for c in &a.combinations {
        if c.unseen {
            writeln!(
                s,
                "  {:<12} unseen: the data do not move it at all",
                c.fixed.name
            )?;
        } else if c.residual > 1e-6 {
            writeln!(
                s,
                "  {}   (only in part: residual {:.3})",
                c.text, c.residual
            )?;
        } else {
            writeln!(s, "  {}", c.text)?;
        }
    }
    for note in &a.notes {
        writeln!(s, "note: {note}")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_printed_rank_tolerance_default_is_the_library_s() {
        let default: f64 = "1e-9".parse().unwrap();
        assert_eq!(default, kincal::solve::rank::DEFAULT_RANK_TOLERANCE);
    }
}
