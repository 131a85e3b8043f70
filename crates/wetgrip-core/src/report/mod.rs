//! Server-rendered SVG plots of results, profiles and materials (plotters,
//! SVG backend, no system fonts).

use crate::job::ResultDocument;
use crate::material::MasterCurvePoint;
use crate::texture::{BinnedSpectrum, HurstFit};
use plotters::prelude::*;

/// A plotting failure (plotters' drawing errors as text).
#[derive(Debug, thiserror::Error)]
#[error("plot: {0}")]
pub struct PlotError(pub String);

fn err<E: std::fmt::Debug>(e: E) -> PlotError {
    PlotError(format!("{e:?}"))
}

const W: u32 = 900;
const H: u32 = 560;

fn palette(i: usize) -> RGBColor {
    const C: [RGBColor; 8] = [
        RGBColor(31, 119, 180),
        RGBColor(214, 39, 40),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
        RGBColor(255, 127, 14),
        RGBColor(140, 86, 75),
        RGBColor(227, 119, 194),
        RGBColor(23, 190, 207),
    ];
    C[i % C.len()]
}

/// Tick labels for log axes: 3 significant digits, exponent form outside 1e-3..1e4.
fn short(v: f64) -> String {
    let a = v.abs();
    if a == 0.0 {
        "0".into()
    } else if !(1e-3..1e4).contains(&a) {
        format!("{v:.0e}")
    } else {
        let s = format!("{v:.3}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| {
            (a.min(v), b.max(v))
        });
    if !lo.is_finite() {
        return (0.0, 1.0);
    }
    let pad = if hi > lo {
        0.05 * (hi - lo)
    } else {
        0.5 * lo.abs().max(1e-12)
    };
    (lo - pad, hi + pad)
}

fn log_range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (lo, hi) = values
        .filter(|v| v.is_finite() && *v > 0.0)
        .fold((f64::INFINITY, 0.0f64), |(a, b), v| (a.min(v), b.max(v)));
    if !lo.is_finite() {
        return (0.1, 10.0);
    }
    (lo / 1.5, hi * 1.5)
}

/// mu per report window for each velocity, from energy (solid) and from
/// the road's work (dashed): the paper's Fig. 8a.
pub fn convergence(doc: &ResultDocument) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (W, H)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let windows = doc
            .results
            .iter()
            .map(|r| r.friction.windows.len())
            .max()
            .unwrap_or(1);
        let (lo, hi) = range(doc.results.iter().flat_map(|r| {
            r.friction
                .windows
                .iter()
                .flat_map(|w| [w.mu_energy, w.mu_work])
        }));
        let mut chart = ChartBuilder::on(&root)
            .caption("Friction per report window", ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(0.5f64..windows as f64 + 0.5, lo..hi)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("report window")
            .y_desc("mu (-)")
            .draw()
            .map_err(err)?;
        for (i, r) in doc.results.iter().enumerate() {
            let c = palette(i);
            let e: Vec<(f64, f64)> = r
                .friction
                .windows
                .iter()
                .enumerate()
                .map(|(k, w)| ((k + 1) as f64, w.mu_energy))
                .collect();
            let wk: Vec<(f64, f64)> = r
                .friction
                .windows
                .iter()
                .enumerate()
                .map(|(k, w)| ((k + 1) as f64, w.mu_work))
                .collect();
            chart
                .draw_series(LineSeries::new(e, c.stroke_width(2)))
                .map_err(err)?
                .label(format!("{} m/s, energy", r.velocity_m_s))
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
            chart
                .draw_series(DashedLineSeries::new(wk, 6, 4, c.stroke_width(1)))
                .map_err(err)?
                .label(format!("{} m/s, work", r.velocity_m_s))
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(1)));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// Equilibrium mu against velocity (log axis) from the chain, with
/// Persson's curve: the paper's Fig. 8b.
pub fn friction(doc: &ResultDocument) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (W, H)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (x0, x1) = log_range(
            doc.results
                .iter()
                .map(|r| r.velocity_m_s)
                .chain(doc.persson.velocities_m_s.iter().copied()),
        );
        let (_, hi) = range(
            doc.results
                .iter()
                .map(|r| r.friction.mu)
                .chain(doc.persson.mu.iter().copied()),
        );
        let mut chart = ChartBuilder::on(&root)
            .caption(
                "Hysteresis friction against sliding velocity",
                ("sans-serif", 22),
            )
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d((x0..x1).log_scale(), 0.0..hi.max(1e-6))
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("sliding velocity (m/s)")
            .y_desc("mu (-)")
            .x_label_formatter(&|v| short(*v))
            .draw()
            .map_err(err)?;
        let chain: Vec<(f64, f64)> = doc
            .results
            .iter()
            .map(|r| (r.velocity_m_s, r.friction.mu))
            .collect();
        let c = palette(0);
        chart
            .draw_series(LineSeries::new(chain.clone(), c.stroke_width(2)))
            .map_err(err)?
            .label("ERE chain (equilibrium mu)")
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
        chart
            .draw_series(chain.iter().map(|&p| Circle::new(p, 4, c.filled())))
            .map_err(err)?;
        let p = palette(1);
        let persson: Vec<(f64, f64)> = doc
            .persson
            .velocities_m_s
            .iter()
            .copied()
            .zip(doc.persson.mu.iter().copied())
            .collect();
        chart
            .draw_series(LineSeries::new(persson, p.stroke_width(2)))
            .map_err(err)?
            .label("Persson")
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], p.stroke_width(2)));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// Penetration depth and mean separation against velocity: the paper's Fig. 6.
pub fn penetration(doc: &ResultDocument) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (W, H)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (x0, x1) = log_range(doc.results.iter().map(|r| r.velocity_m_s));
        let (lo, hi) = range(
            doc.results
                .iter()
                .flat_map(|r| [r.penetration.depth_mm, r.penetration.mean_separation_mm]),
        );
        let mut chart = ChartBuilder::on(&root)
            .caption("Penetration against sliding velocity", ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d((x0..x1).log_scale(), lo.min(0.0)..hi)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("sliding velocity (m/s)")
            .y_desc("length (mm)")
            .x_label_formatter(&|v| short(*v))
            .draw()
            .map_err(err)?;
        for (i, (name, get)) in [
            (
                "penetration depth",
                (|r: &crate::job::VelocityDocument| r.penetration.depth_mm)
                    as fn(&crate::job::VelocityDocument) -> f64,
            ),
            ("mean separation", |r| r.penetration.mean_separation_mm),
        ]
        .into_iter()
        .enumerate()
        {
            let c = palette(i);
            let pts: Vec<(f64, f64)> = doc
                .results
                .iter()
                .map(|r| (r.velocity_m_s, get(r)))
                .collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
                .map_err(err)?
                .label(name)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))
                .map_err(err)?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// The deformed rubber over the texture at the end of penetration, whole
/// window above and a zoom around the deepest point below: the paper's Fig. 7.
pub fn shape(doc: &ResultDocument, velocity_m_s: f64) -> Result<String, PlotError> {
    let r = doc
        .results
        .iter()
        .min_by(|a, b| {
            (a.velocity_m_s - velocity_m_s)
                .abs()
                .total_cmp(&(b.velocity_m_s - velocity_m_s).abs())
        })
        .ok_or_else(|| PlotError("the result has no velocity".into()))?;
    let s = &r.penetration.shape;
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (W, H + 200)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (top, bottom) = root.split_vertically(H / 2 + 60);
        let deepest = s
            .rubber_mm
            .iter()
            .enumerate()
            .min_by(|a, b| a.1.total_cmp(b.1))
            .map_or(0, |(i, _)| i);
        let span = s.x_mm.last().copied().unwrap_or(1.0);
        let zoom_half = (span / 20.0).max(1e-3);
        let centre = s.x_mm.get(deepest).copied().unwrap_or(0.0);
        for (area, (x0, x1), title) in [
            (
                &top,
                (0.0, span.max(1e-9)),
                format!("Deformed rubber over the texture at {} m/s", r.velocity_m_s),
            ),
            (
                &bottom,
                (centre - zoom_half, centre + zoom_half),
                format!("zoom: {:.2} mm around the deepest point", 2.0 * zoom_half),
            ),
        ] {
            let inside = |x: f64| x >= x0 && x <= x1;
            let (lo, hi) = range(
                s.x_mm
                    .iter()
                    .zip(s.rubber_mm.iter().zip(&s.texture_mm))
                    .filter(|(x, _)| inside(**x))
                    .flat_map(|(_, (a, b))| [*a, *b]),
            );
            let mut chart = ChartBuilder::on(area)
                .caption(title, ("sans-serif", 20))
                .margin(10)
                .x_label_area_size(40)
                .y_label_area_size(60)
                .build_cartesian_2d(x0..x1, lo..hi)
                .map_err(err)?;
            chart
                .configure_mesh()
                .x_desc("position in the contact window (mm)")
                .y_desc("height (mm)")
                .draw()
                .map_err(err)?;
            let tex: Vec<(f64, f64)> = s
                .x_mm
                .iter()
                .copied()
                .zip(s.texture_mm.iter().copied())
                .filter(|p| inside(p.0))
                .collect();
            let rub: Vec<(f64, f64)> = s
                .x_mm
                .iter()
                .copied()
                .zip(s.rubber_mm.iter().copied())
                .filter(|p| inside(p.0))
                .collect();
            let (ct, cr) = (RGBColor(90, 90, 90), palette(0));
            chart
                .draw_series(LineSeries::new(tex, ct.stroke_width(1)))
                .map_err(err)?
                .label("texture")
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], ct.stroke_width(1)));
            chart
                .draw_series(LineSeries::new(rub, cr.stroke_width(2)))
                .map_err(err)?
                .label("rubber")
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], cr.stroke_width(2)));
            chart
                .configure_series_labels()
                .background_style(WHITE.mix(0.8))
                .border_style(BLACK)
                .draw()
                .map_err(err)?;
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// A profile's heights (mm) against distance (mm).
pub fn profile(x_mm: &[f64], h_mm: &[f64], name: &str) -> Result<String, PlotError> {
    // Thousands of points per pixel column add nothing but bytes.
    let stride = (x_mm.len() / 4000).max(1);
    let pts: Vec<(f64, f64)> = x_mm
        .iter()
        .zip(h_mm)
        .step_by(stride)
        .map(|(x, h)| (*x, *h))
        .collect();
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (W, H)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (x0, x1) = range(pts.iter().map(|p| p.0));
        let (lo, hi) = range(pts.iter().map(|p| p.1));
        let mut chart = ChartBuilder::on(&root)
            .caption(format!("Profile {name}"), ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(x0..x1, lo..hi)
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("distance (mm)")
            .y_desc("height (mm)")
            .draw()
            .map_err(err)?;
        let c = palette(0);
        chart
            .draw_series(LineSeries::new(pts, c.stroke_width(1)))
            .map_err(err)?
            .label("prepared profile (cropped, detrended)")
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(1)));
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// The binned 1D spectrum (log-log) with the Hurst fit line.
pub fn psd(b: &BinnedSpectrum, fit: Option<&HurstFit>) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (W, H)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (x0, x1) = log_range(b.q_per_m.iter().copied());
        let (y0, y1) = log_range(b.c1d_m3.iter().copied());
        let mut chart = ChartBuilder::on(&root)
            .caption("Power spectrum", ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("wavenumber q (rad/m)")
            .y_desc("C1D (m^3)")
            .x_label_formatter(&|v| short(*v))
            .y_label_formatter(&|v| short(*v))
            .draw()
            .map_err(err)?;
        let c = palette(0);
        let pts: Vec<(f64, f64)> = b
            .q_per_m
            .iter()
            .copied()
            .zip(b.c1d_m3.iter().copied())
            .filter(|p| p.1 > 0.0)
            .collect();
        chart
            .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
            .map_err(err)?
            .label("binned C1D")
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
        chart
            .draw_series(pts.iter().map(|&p| Circle::new(p, 3, c.filled())))
            .map_err(err)?;
        if let Some(f) = fit {
            let two_pi = 2.0 * std::f64::consts::PI;
            let (qa, qb) = (two_pi / f.band_m.1, two_pi / f.band_m.0);
            let line: Vec<(f64, f64)> = (0..=20)
                .map(|k| qa * (qb / qa).powf(k as f64 / 20.0))
                .map(|q| (q, f.c1d_at(q)))
                .collect();
            let p = palette(1);
            chart
                .draw_series(DashedLineSeries::new(line, 8, 5, p.stroke_width(2)))
                .map_err(err)?
                .label(format!("fit, H = {:.3}", f.hurst))
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], p.stroke_width(2)));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// E', E'' (MPa, log) and tan delta against frequency (log).
pub fn master_curve(
    points: &[MasterCurvePoint],
    name: &str,
    temperature_c: f64,
) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (W, H)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let (x0, x1) = log_range(points.iter().map(|p| p.frequency_hz));
        let (y0, y1) = log_range(
            points
                .iter()
                .flat_map(|p| [p.storage_pa / 1e6, p.loss_pa / 1e6, p.tan_delta]),
        );
        let mut chart = ChartBuilder::on(&root)
            .caption(
                format!("Master curve of {name} at {temperature_c} degC"),
                ("sans-serif", 22),
            )
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(70)
            .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
            .map_err(err)?;
        chart
            .configure_mesh()
            .x_desc("frequency (Hz)")
            .y_desc("E', E'' (MPa); tan delta (-)")
            .x_label_formatter(&|v| short(*v))
            .y_label_formatter(&|v| short(*v))
            .draw()
            .map_err(err)?;
        for (i, (label, get)) in [
            (
                "E' (MPa)",
                (|p: &MasterCurvePoint| p.storage_pa / 1e6) as fn(&MasterCurvePoint) -> f64,
            ),
            ("E'' (MPa)", |p| p.loss_pa / 1e6),
            ("tan delta", |p| p.tan_delta),
        ]
        .into_iter()
        .enumerate()
        {
            let c = palette(i);
            let pts: Vec<(f64, f64)> = points.iter().map(|p| (p.frequency_hz, get(p))).collect();
            chart
                .draw_series(LineSeries::new(pts, c.stroke_width(2)))
                .map_err(err)?
                .label(label)
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(err)?;
        root.present().map_err(err)?;
    }
    Ok(svg)
}

/// An optional figure as a CSV field (empty when absent).
fn field(v: Option<f64>) -> String {
    v.map(|x| x.to_string()).unwrap_or_default()
}

fn flag(v: Option<bool>) -> String {
    v.map(|b| b.to_string()).unwrap_or_default()
}

/// The columns of [`results_csv`].
pub const RESULTS_CSV_HEADER: &str = "segment,start_chainage_m,end_chainage_m,mpd_mm,velocity_m_s,patches,failed_patches,\
mu,mu_std_error,mu_ci95_low,mu_ci95_high,mu_patch_std,mu_work,mu_work_ci95_low,mu_work_ci95_high,\
depth_mm,mean_separation_mm,contact_ratio,temperature_rise_max_c,persson_mu,target_reached,flagged,flagged_certain";

/// The figures of one (segment or job, velocity) row after its leading
/// segment columns.
fn sample_fields(v_m_s: f64, s: &crate::SampleDocument, persson: Option<f64>) -> String {
    let mean = |st: &Option<crate::sampling::PatchStats>| st.as_ref().map(|x| x.mean);
    let ci = |st: &Option<crate::sampling::PatchStats>, i: usize| {
        st.as_ref().and_then(|x| x.ci95).map(|c| c[i])
    };
    let mu = &s.mu;
    [
        v_m_s.to_string(),
        mu.as_ref().map_or(0, |x| x.n).to_string(),
        s.failed_patches.to_string(),
        field(mean(mu)),
        field(mu.as_ref().and_then(|x| x.std_error)),
        field(ci(mu, 0)),
        field(ci(mu, 1)),
        field(mu.as_ref().and_then(|x| x.std)),
        field(mean(&s.mu_work)),
        field(ci(&s.mu_work, 0)),
        field(ci(&s.mu_work, 1)),
        field(mean(&s.depth_mm)),
        field(mean(&s.mean_separation_mm)),
        field(mean(&s.contact_ratio)),
        field(mean(&s.temperature_rise_max_c)),
        field(persson),
        flag(s.target_reached),
        flag(s.flagged),
        flag(s.flagged_certain),
    ]
    .join(",")
}

/// The result as a table: a row per segment and velocity for a survey
/// line, else a row per velocity with the segment columns empty; each with
/// the patch count, mu's mean, standard error and 95 % interval, and the
/// means of the other figures.
pub fn results_csv(doc: &ResultDocument) -> String {
    let mut s = String::from(RESULTS_CSV_HEADER);
    s.push('\n');
    if doc.segments.is_empty() {
        for r in &doc.results {
            s.push_str(",,,,");
            s.push_str(&sample_fields(
                r.velocity_m_s,
                &r.sampling,
                Some(r.persson_mu),
            ));
            s.push('\n');
        }
    }
    for g in &doc.segments {
        for r in &g.results {
            s.push_str(&format!(
                "{},{},{},{},",
                g.index,
                g.start_chainage_m,
                g.end_chainage_m,
                field(g.mpd_mm)
            ));
            s.push_str(&sample_fields(r.velocity_m_s, &r.sampling, r.persson_mu));
            s.push('\n');
        }
    }
    s
}

/// The columns of [`patches_csv`].
pub const PATCHES_CSV_HEADER: &str = "segment,patch,velocity_m_s,start_mm,chainage_m,mu,mu_work,depth_mm,\
mean_separation_mm,contact_ratio,temperature_rise_max_c,temperature_rise_mean_c,load_work_share,error";

/// Every patch the result counts, a row per (segment, patch, velocity).
pub fn patches_csv(doc: &ResultDocument) -> String {
    let mut s = String::from(PATCHES_CSV_HEADER);
    s.push('\n');
    let mut rows = |v_m_s: f64, sample: &crate::SampleDocument| {
        for p in &sample.patches {
            let error = p.error.as_deref().unwrap_or("").replace(['"', '\n'], "'");
            s.push_str(&format!(
                "{},{},{},{},{},{},{},{},{},{},{},{},{},\"{}\"\n",
                p.segment,
                p.patch,
                v_m_s,
                p.start_mm,
                p.chainage_m,
                field(p.mu),
                field(p.mu_work),
                field(p.depth_mm),
                field(p.mean_separation_mm),
                field(p.contact_ratio),
                field(p.temperature_rise_max_c),
                field(p.temperature_rise_mean_c),
                field(p.load_work_share),
                error
            ));
        }
    };
    if doc.segments.is_empty() {
        for r in &doc.results {
            rows(r.velocity_m_s, &r.sampling);
        }
    }
    for g in &doc.segments {
        for r in &g.results {
            rows(r.velocity_m_s, &r.sampling);
        }
    }
    s
}

mod survey;
pub use survey::{geojson, road, spread, Alignment, MAX_ALIGNMENT_POINTS};

#[cfg(test)]
mod tests;
