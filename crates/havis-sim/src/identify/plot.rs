//! `identify.png`: measured against fitted FRFs, magnitude and phase of both paths, and the
//! coherence.
//!
//! # Design
//! Three stacked panels on a logarithmic frequency axis over the fitted band: |G| of both
//! paths (measured as thin lines, fitted as thick ones, the rational fits of
//! [`super::rational`] dashed in a darker shade, log scale), their phases (degrees,
//! unwrapped; the rational fits' on the physical fit's branch), and the multiple coherence (0..1) shaded under its curve. The font is the
//! crate's embedded one ([`crate::plot`]).

use std::path::Path;

use plotters::prelude::*;

use crate::plot::{err, register_font, PlotError, FONT, SIZE_PX};

use super::Identification;

fn unwrap_deg(ph: &[f64]) -> Vec<f64> {
    let mut out = Vec::with_capacity(ph.len());
    let mut offset = 0.0;
    let mut prev: Option<f64> = None;
    for &p in ph {
        if !p.is_finite() {
            out.push(f64::NAN);
            continue;
        }
        if let Some(q) = prev {
            while p + offset - q > 180.0 {
                offset -= 360.0;
            }
            while p + offset - q < -180.0 {
                offset += 360.0;
            }
        }
        let v = p + offset;
        prev = Some(v);
        out.push(v);
    }
    out
}

/// Draw the figure.
pub fn identify_png(path: &Path, id: &Identification) -> Result<(), PlotError> {
    register_font();
    let e = err(path);
    let root = BitMapBackend::new(path, (SIZE_PX.0, SIZE_PX.1 * 3 / 2)).into_drawing_area();
    root.fill(&WHITE).map_err(&e)?;
    let panels = root.split_evenly((3, 1));
    let fr = &id.frfs;
    let (lo, hi) = id.options.band_hz;
    let idx: Vec<usize> = (0..fr.freqs_hz.len()).filter(|&k| fr.freqs_hz[k] >= lo && fr.freqs_hz[k] <= hi).collect();
    let f: Vec<f64> = idx.iter().map(|&k| fr.freqs_hz[k]).collect();
    let (fit_coil, fit_base) = id.model_frfs(&f);
    let rational = id.rational_frfs(&f);
    // The coil path where it was measured (the multisine's lines); NaN (a gap) elsewhere.
    let coil: Vec<_> = idx
        .iter()
        .map(|&k| {
            if id.fit.coil_bins.binary_search(&k).is_ok() {
                fr.coil(k)
            } else {
                realfft::num_complex::Complex::new(f64::NAN, f64::NAN)
            }
        })
        .collect();
    let base: Vec<_> = idx.iter().map(|&k| fr.base(k)).collect();
    let blue = RGBColor(31, 119, 180);
    let orange = RGBColor(255, 127, 14);
    // Magnitudes.
    let mags = coil
        .iter()
        .chain(&base)
        .chain(&fit_coil)
        .chain(&fit_base)
        .chain(rational.iter().flat_map(|(_, g)| g))
        .map(|g| g.norm())
        .filter(|v| v.is_finite() && *v > 0.0);
    let (mut m_lo, mut m_hi) = mags.fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
    if !(m_lo.is_finite() && m_hi > m_lo) {
        (m_lo, m_hi) = (1e-3, 10.0);
    }
    let title = format!("havis identify: measured (thin), fitted (thick), rational (dashed) FRFs, {}", id.source);
    let mut c = ChartBuilder::on(&panels[0])
        .caption(title, (FONT, 24))
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(70)
        .build_cartesian_2d((lo..hi).log_scale(), (m_lo / 2.0..m_hi * 2.0).log_scale())
        .map_err(&e)?;
    c.configure_mesh().x_desc("Frequency (Hz)").y_desc("|G|").label_style((FONT, 16)).draw().map_err(&e)?;
    for (meas, fit, col, name) in
        [(&coil, &fit_coil, blue, "coil V -> payload (m/s^2/V)"), (&base, &fit_base, orange, "base -> payload")]
    {
        let pts: Vec<(f64, f64)> =
            f.iter().zip(meas.iter()).map(|(f, g)| (*f, g.norm())).filter(|p| p.1.is_finite() && p.1 > 0.0).collect();
        c.draw_series(LineSeries::new(pts, ShapeStyle::from(&col).stroke_width(1))).map_err(&e)?;
        let pts: Vec<(f64, f64)> =
            f.iter().zip(fit.iter()).map(|(f, g)| (*f, g.norm())).filter(|p| p.1.is_finite() && p.1 > 0.0).collect();
        c.draw_series(LineSeries::new(pts, ShapeStyle::from(&col).stroke_width(3)))
            .map_err(&e)?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], ShapeStyle::from(&col).stroke_width(3)));
    }
    for ((path, g), r) in rational.iter().zip(&id.rational) {
        let col = if *path == "coil" { RGBColor(10, 60, 110) } else { RGBColor(160, 70, 0) };
        let pts: Vec<(f64, f64)> =
            f.iter().zip(g).map(|(f, g)| (*f, g.norm())).filter(|p| p.1.is_finite() && p.1 > 0.0).collect();
        let style = ShapeStyle::from(&col).stroke_width(2);
        c.draw_series(DashedLineSeries::new(pts, 8, 5, style))
            .map_err(&e)?
            .label(format!("{path}: rational, {} mechanical poles", r.order))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], style));
    }
    c.configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .label_font((FONT, 16))
        .draw()
        .map_err(&e)?;
    // Phases.
    let ph = |v: &[realfft::num_complex::Complex<f64>]| {
        unwrap_deg(&v.iter().map(|g| g.arg().to_degrees()).collect::<Vec<_>>())
    };
    let series = [ph(&coil), ph(&fit_coil), ph(&base), ph(&fit_base)];
    // The rational fits' phases, on the physical fit's branch (the nearest multiple of 360
    // degrees at the band's bottom).
    let rational_ph: Vec<(RGBColor, Vec<f64>)> = rational
        .iter()
        .map(|(path, g)| {
            let (col, phys) =
                if *path == "coil" { (RGBColor(10, 60, 110), &series[1]) } else { (RGBColor(160, 70, 0), &series[3]) };
            let mut p = ph(g);
            let at = (0..p.len()).find(|&i| p[i].is_finite() && phys[i].is_finite());
            if let Some(i) = at {
                let shift = 360.0 * ((phys[i] - p[i]) / 360.0).round();
                p.iter_mut().for_each(|v| *v += shift);
            }
            (col, p)
        })
        .collect();
    // The axis spans the fitted phases (a noisy measured phase unwraps far off).
    let (p_lo, p_hi) = [&series[1], &series[3]]
        .into_iter()
        .chain(rational_ph.iter().map(|(_, p)| p))
        .flatten()
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(*v), b.max(*v)));
    let (p_lo, p_hi) = if p_hi > p_lo { (p_lo - 60.0, p_hi + 60.0) } else { (-180.0, 180.0) };
    let mut c = ChartBuilder::on(&panels[1])
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(70)
        .build_cartesian_2d((lo..hi).log_scale(), p_lo..p_hi)
        .map_err(&e)?;
    c.configure_mesh().x_desc("Frequency (Hz)").y_desc("phase (deg)").label_style((FONT, 16)).draw().map_err(&e)?;
    for (i, s) in series.iter().enumerate() {
        let col = if i < 2 { blue } else { orange };
        let w = if i % 2 == 0 { 1 } else { 3 };
        let pts: Vec<(f64, f64)> =
            f.iter().zip(s).map(|(f, p)| (*f, p.clamp(p_lo, p_hi))).filter(|p| p.1.is_finite()).collect();
        c.draw_series(LineSeries::new(pts, ShapeStyle::from(&col).stroke_width(w))).map_err(&e)?;
    }
    for (col, p) in &rational_ph {
        let pts: Vec<(f64, f64)> =
            f.iter().zip(p).map(|(f, p)| (*f, p.clamp(p_lo, p_hi))).filter(|p| p.1.is_finite()).collect();
        c.draw_series(DashedLineSeries::new(pts, 8, 5, ShapeStyle::from(col).stroke_width(2))).map_err(&e)?;
    }
    // Coherence, shaded.
    let mut c = ChartBuilder::on(&panels[2])
        .margin(12)
        .x_label_area_size(36)
        .y_label_area_size(70)
        .build_cartesian_2d((lo..hi).log_scale(), 0.0..1.05)
        .map_err(&e)?;
    c.configure_mesh()
        .x_desc("Frequency (Hz)")
        .y_desc("multiple coherence")
        .label_style((FONT, 16))
        .draw()
        .map_err(&e)?;
    let pts: Vec<(f64, f64)> =
        idx.iter().map(|&k| (fr.freqs_hz[k], fr.coherence[k])).filter(|p| p.1.is_finite()).collect();
    let half = fr.resolution_hz / 2.0;
    let shade = RGBColor(120, 120, 120).mix(0.35).filled();
    c.draw_series(pts.iter().map(|(f, g)| Rectangle::new([(f - half, 0.0), (f + half, *g)], shade))).map_err(&e)?;
    c.draw_series(LineSeries::new(pts, ShapeStyle::from(&BLACK).stroke_width(1))).map_err(&e)?;
    // Misfit bands, marked in red under the coherence.
    for b in id.fit.bands.iter().filter(|b| b.misfit) {
        c.draw_series(std::iter::once(Rectangle::new([(b.band_hz.0, 0.0), (b.band_hz.1, 0.05)], RED.filled())))
            .map_err(&e)?;
    }
    root.present().map_err(&e)?;
    Ok(())
}
