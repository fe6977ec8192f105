//! The figures of each experiment, built from its report with `export::figures`.

use super::report::BalanceReport;
use super::run_folder::Stage;
use super::sweep::{Setup, SigmaRow};
use crate::error::Result;
use crate::export::figures::{save, Figure, Legend, Panel, Series, Style};

/// Tolerated RMSD of vestibular-loss patients relying on proprioception (paper's ref. 23).
pub const TOLERATED_RMSD_DEG: f64 = 1.5;

/// Words that differ between the standing and the bicycle figures.
struct Labels {
    stem: &'static str,
    angle: &'static str,
    limit_event: &'static str,
    tolerance_line: bool,
}

/// Fig. 2 (CIP) or Fig. 4 (bicycles): A (RMSD and limit excursions vs σ), B (PSD at the "V"),
/// C (example trace).
pub fn balance(stage: &mut Stage, setup: &Setup, r: &BalanceReport) -> Result<()> {
    let dir = stage.dir().to_path_buf();
    let labels = if r.plant == "cip" {
        Labels {
            stem: "fig2",
            angle: "θ",
            limit_event: "CoG leaves AoS",
            tolerance_line: true,
        }
    } else {
        Labels {
            stem: "fig4",
            angle: "combined CoG lean",
            limit_event: "steer exceeds critical",
            tolerance_line: false,
        }
    };
    let mut rmsd = Panel::new(
        format!(
            "A  RMSD of {} about its mean ({})",
            labels.angle,
            r.plant.to_uppercase()
        ),
        "noise scale σ",
        "RMSD (deg)",
    );
    rmsd.x_log = true;
    rmsd.y_log = true;
    rmsd.legend = Legend::UpperLeft;
    let rmsd_of = |row: &SigmaRow| row.rmsd_deg_mean;
    let sd_of = |row: &SigmaRow| row.rmsd_deg_sd;
    rmsd.series.push(row_series(
        "rate controller (LQG)",
        &r.rows,
        rmsd_of,
        Some(sd_of),
    ));
    if let Some(sp) = &r.spiking {
        let label = format!("spiking, N = {}", sp.recurrent_neurons);
        rmsd.series
            .push(row_series(&label, &sp.rows, rmsd_of, Some(sd_of)).color(3));
    }
    if labels.tolerance_line {
        rmsd.hlines
            .push((TOLERATED_RMSD_DEG, "1.5° tolerated (ref. 23)".into()));
    }
    if let Some(s) = r.critical_sigma {
        rmsd.vlines.push((s, labels.limit_event.into()));
    }
    // A grid where every σ fell has no "V" to mark: the panel shows the falls instead.
    if r.rmsd_deg_at_example.is_finite() {
        rmsd.markers
            .push((r.example_sigma, r.rmsd_deg_at_example, "V".into()));
    }

    let mut outside = Panel::new(
        "A  time outside the critical interval",
        "noise scale σ",
        "proportion of time",
    );
    outside.x_log = true;
    outside.legend = Legend::UpperLeft;
    let finite: Vec<_> = r
        .rows
        .iter()
        .filter(|row| row.proportion_outside_mean.is_finite())
        .collect();
    outside.series.push(
        Series::new(
            "proportion outside",
            finite.iter().map(|row| row.sigma).collect(),
            finite
                .iter()
                .map(|row| row.proportion_outside_mean)
                .collect(),
        )
        .style(Style::LinePoints)
        .color(1),
    );
    outside.series.push(
        Series::new(
            "fraction of runs fallen",
            r.rows.iter().map(|row| row.sigma).collect(),
            r.rows.iter().map(|row| row.fell_fraction).collect(),
        )
        .style(Style::LinePoints)
        .color(2),
    );
    if let Some(s) = r.critical_sigma {
        outside.vlines.push((s, labels.limit_event.into()));
    }
    if r.plant != "cip" {
        outside = steer_panel(r);
    }
    save(
        &Figure {
            panels: vec![rmsd, outside],
            columns: 2,
            width_px: 1400,
            height_px: 560,
        },
        &dir.join(format!("{}a", labels.stem)),
    )?;
    stage.record_figure(&format!("{}a", labels.stem));

    if let Some(psd) = &r.psd {
        let mut p = Panel::new(
            format!("B  PSD of {} at σ = {:.3e}", labels.angle, r.example_sigma),
            "frequency (Hz)",
            "PSD (deg²/Hz)",
        );
        p.x_log = true;
        p.y_log = true;
        p.legend = Legend::Hidden;
        let keep: Vec<usize> = (1..psd.freq_hz.len())
            .filter(|&i| psd.density[i] > 0.0)
            .collect();
        let deg2 = (180.0 / std::f64::consts::PI).powi(2);
        p.series.push(Series::new(
            "",
            keep.iter().map(|&i| psd.freq_hz[i]).collect(),
            keep.iter().map(|&i| psd.density[i] * deg2).collect(),
        ));
        save(
            &Figure {
                panels: vec![p],
                columns: 1,
                width_px: 800,
                height_px: 560,
            },
            &dir.join(format!("{}b", labels.stem)),
        )?;
        stage.record_figure(&format!("{}b", labels.stem));
    }

    if !r.example_trace.is_empty() {
        let dt = setup.loop_spec.dt_s;
        let mut p = Panel::new(
            format!("C  example {} at σ = {:.3e}", labels.angle, r.example_sigma),
            "time (s)",
            format!("{} (deg)", labels.angle),
        );
        p.legend = Legend::Hidden;
        p.series.push(Series::new(
            "",
            (0..r.example_trace.len())
                .map(|k| setup.loop_spec.warmup_s + k as f64 * dt)
                .collect(),
            r.example_trace.iter().map(|v| v.to_degrees()).collect(),
        ));
        p.hlines
            .push((setup.target[0].to_degrees(), "target c".into()));
        let mut panels = vec![p];
        if let (Some(sp), Some(s)) = (&r.spiking, r.spiking.as_ref().and_then(|s| s.example_sigma))
        {
            if let Some((rate, spiking)) = &sp.example_traces {
                panels.push(same_noise_panel(setup, labels.angle, s, rate, spiking));
            }
        }
        let rows = panels.len() as u32;
        save(
            &Figure {
                panels,
                columns: 1,
                width_px: 1200,
                height_px: 480 * rows,
            },
            &dir.join(format!("{}c", labels.stem)),
        )?;
        stage.record_figure(&format!("{}c", labels.stem));
    }
    Ok(())
}

/// A per-σ series of `value` (with optional error bars) over the rows where it is finite.
fn row_series(
    label: &str,
    rows: &[SigmaRow],
    value: impl Fn(&SigmaRow) -> f64,
    err: Option<fn(&SigmaRow) -> f64>,
) -> Series {
    let kept: Vec<&SigmaRow> = rows.iter().filter(|row| value(row).is_finite()).collect();
    let series = Series::new(
        label,
        kept.iter().map(|row| row.sigma).collect(),
        kept.iter().map(|row| value(row)).collect(),
    )
    .style(Style::LinePoints);
    match err {
        Some(e) => series.y_err(kept.iter().map(|row| e(row)).collect()),
        None => series,
    }
}

/// Rate and spiking traces on the same noise (seed 0).
fn same_noise_panel(
    setup: &Setup,
    angle: &str,
    sigma: f64,
    rate: &[f64],
    spiking: &[f64],
) -> Panel {
    let dt = setup.loop_spec.dt_s;
    let t = |n: usize| -> Vec<f64> {
        (0..n)
            .map(|k| setup.loop_spec.warmup_s + k as f64 * dt)
            .collect()
    };
    let deg = |v: &[f64]| -> Vec<f64> { v.iter().map(|x| x.to_degrees()).collect() };
    let mut p = Panel::new(
        format!("C  {angle} at σ = {sigma:.3e}, rate and spiking controllers on the same noise"),
        "time (s)",
        format!("{angle} (deg)"),
    );
    p.legend = Legend::UpperLeft;
    p.series
        .push(Series::new("rate (LQG)", t(rate.len()), deg(rate)));
    p.series
        .push(Series::new("spiking", t(spiking.len()), deg(spiking)).color(3));
    p
}

/// Fig. 4A's second axis: the largest steering angle in each (one-minute) run against the
/// critical steering angle.
fn steer_panel(r: &BalanceReport) -> Panel {
    let mut p = Panel::new(
        "A  maximum steering angle per run",
        "noise scale σ",
        "max |δ| (deg)",
    );
    p.x_log = true;
    p.legend = Legend::UpperLeft;
    let steer = |row: &SigmaRow| row.max_limit_joint_deg_mean;
    p.series
        .push(row_series("max steering angle", &r.rows, steer, None).color(1));
    if let Some(sp) = &r.spiking {
        p.series
            .push(row_series("max steering angle, spiking", &sp.rows, steer, None).color(3));
    }
    p.hlines.push((
        r.limit_interval_rad.1.to_degrees(),
        format!("critical {:.2}°", r.limit_interval_rad.1.to_degrees()),
    ));
    p
}
