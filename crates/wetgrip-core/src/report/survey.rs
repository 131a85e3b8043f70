//! The survey outputs: the grip along the road and the patch spread as SVG,
//! and the segments as GeoJSON (RFC 7946) over an alignment.

use super::{err, palette, range, PlotError, H, W};
use crate::job::ResultDocument;
use crate::sampling::PatchStats;
use crate::SampleDocument;
use plotters::prelude::*;

/// A survey line's alignment: chainage (m) to WGS 84 longitude and
/// latitude (degrees), piecewise linear between its points.
#[derive(Debug, Clone, PartialEq)]
pub struct Alignment {
    /// (chainage m, longitude deg, latitude deg), chainage strictly increasing.
    pub points: Vec<(f64, f64, f64)>,
}

/// Most points an alignment may have.
pub const MAX_ALIGNMENT_POINTS: usize = 1_000_000;

impl Alignment {
    /// Reads `chainage_m,longitude,latitude` rows (a header line and `#`
    /// comments allowed); errors name the line and what is allowed.
    pub fn from_csv(text: &str) -> Result<Alignment, String> {
        let mut points: Vec<(f64, f64, f64)> = Vec::new();
        for (k, line) in text.lines().enumerate() {
            let n = k + 1;
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let cells: Vec<&str> = line.split([',', ';', '\t']).map(str::trim).collect();
            let nums: Option<Vec<f64>> = cells.iter().map(|c| c.parse::<f64>().ok()).collect();
            let Some(nums) = nums else {
                if points.is_empty() && k == 0 {
                    continue; // the header
                }
                return Err(format!(
                    "line {n}: expected three numbers chainage_m,longitude,latitude, got '{line}'"
                ));
            };
            if nums.len() != 3 {
                return Err(format!(
                    "line {n}: expected 3 columns (chainage_m,longitude,latitude), got {}",
                    nums.len()
                ));
            }
            let (c, lon, lat) = (nums[0], nums[1], nums[2]);
            if !(c.is_finite() && (-180.0..=180.0).contains(&lon) && (-90.0..=90.0).contains(&lat))
            {
                return Err(format!(
                    "line {n}: longitude must be -180 to 180 and latitude -90 to 90 degrees, got {lon}, {lat}"
                ));
            }
            if let Some(&(prev, _, _)) = points.last() {
                if c <= prev {
                    return Err(format!(
                        "line {n}: chainage must increase, got {c} m after {prev} m"
                    ));
                }
            }
            if points.len() >= MAX_ALIGNMENT_POINTS {
                return Err(format!("more than {MAX_ALIGNMENT_POINTS} points"));
            }
            points.push((c, lon, lat));
        }
        if points.len() < 2 {
            return Err("an alignment needs at least 2 points".into());
        }
        Ok(Alignment { points })
    }

    /// The position at chainage `c`, m, if the alignment covers it.
    pub fn at(&self, c: f64) -> Option<[f64; 2]> {
        let p = &self.points;
        let (first, last) = (p[0].0, p[p.len() - 1].0);
        if !(first - 1e-9..=last + 1e-9).contains(&c) {
            return None;
        }
        let i = p.partition_point(|q| q.0 <= c).clamp(1, p.len() - 1);
        let (a, b) = (p[i - 1], p[i]);
        let t = ((c - a.0) / (b.0 - a.0)).clamp(0.0, 1.0);
        Some([a.1 + t * (b.1 - a.1), a.2 + t * (b.2 - a.2)])
    }

    /// The line from chainage `a` to `b`: its ends and the points between.
    fn line(&self, a: f64, b: f64) -> Option<Vec<[f64; 2]>> {
        let mut out = vec![self.at(a)?];
        // The points strictly inside, found by bisection: a long alignment
        // and many segments stay O(segments log points + points).
        let p = &self.points;
        let (from, to) = (
            p.partition_point(|q| q.0 <= a),
            p.partition_point(|q| q.0 < b),
        );
        out.extend(p[from..to.max(from)].iter().map(|q| [q.1, q.2]));
        out.push(self.at(b)?);
        Some(out)
    }
}

fn stats_json(s: &Option<PatchStats>) -> serde_json::Value {
    serde_json::to_value(s).unwrap_or(serde_json::Value::Null)
}

fn velocity_properties(v_m_s: f64, s: &SampleDocument, persson: Option<f64>) -> serde_json::Value {
    serde_json::json!({
        "velocity_m_s": v_m_s,
        "patches": s.mu.as_ref().map_or(0, |m| m.n),
        "failed_patches": s.failed_patches,
        "mu": stats_json(&s.mu),
        "mu_work": stats_json(&s.mu_work),
        "depth_mm": stats_json(&s.depth_mm),
        "contact_ratio": stats_json(&s.contact_ratio),
        "temperature_rise_max_c": stats_json(&s.temperature_rise_max_c),
        "persson_mu": persson,
        "target_reached": s.target_reached,
        "flagged": s.flagged,
        "flagged_certain": s.flagged_certain,
    })
}

/// The chainage a job without segments samples, m: from its first patch's
/// start to its last patch's road end (contact length + sliding distance).
fn job_range_m(doc: &ResultDocument) -> Option<(f64, f64)> {
    let s = &doc.settings;
    let road = s.elements as f64 * s.spacing_um * 1e-6 + s.slide_mm * 1e-3;
    let starts = doc
        .results
        .iter()
        .flat_map(|r| r.sampling.patches.iter().map(|p| p.chainage_m));
    let (lo, hi) = starts.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), c| {
        (a.min(c), b.max(c))
    });
    lo.is_finite().then_some((lo, hi + road))
}

/// The result as a GeoJSON FeatureCollection (RFC 7946, WGS 84
/// longitude, latitude): a LineString per survey segment (or one over the
/// chainage a job's patches sample) with its figures as properties.
/// Errors when the alignment does not cover a segment.
pub fn geojson(doc: &ResultDocument, alignment: &Alignment) -> Result<String, String> {
    let cover = |a: f64, b: f64| {
        alignment.line(a, b).ok_or_else(|| {
            let p = &alignment.points;
            format!(
                "the alignment covers chainage {} to {} m, the result {a} to {b} m",
                p[0].0,
                p[p.len() - 1].0
            )
        })
    };
    let mut features = Vec::new();
    if doc.segments.is_empty() {
        let (a, b) = job_range_m(doc).ok_or("the result has no patch")?;
        let results: Vec<_> = doc
            .results
            .iter()
            .map(|r| velocity_properties(r.velocity_m_s, &r.sampling, Some(r.persson_mu)))
            .collect();
        features.push(serde_json::json!({
            "type": "Feature",
            "geometry": {"type": "LineString", "coordinates": cover(a, b)?},
            "properties": {"start_chainage_m": a, "end_chainage_m": b, "results": results},
        }));
    }
    for g in &doc.segments {
        let results: Vec<_> = g
            .results
            .iter()
            .map(|r| velocity_properties(r.velocity_m_s, &r.sampling, r.persson_mu))
            .collect();
        features.push(serde_json::json!({
            "type": "Feature",
            "geometry": {"type": "LineString", "coordinates": cover(g.start_chainage_m, g.end_chainage_m)?},
            "properties": {
                "segment": g.index,
                "start_chainage_m": g.start_chainage_m,
                "end_chainage_m": g.end_chainage_m,
                "mpd_mm": g.mpd_mm,
                "error": g.error,
                "results": results,
            },
        }));
    }
    Ok(serde_json::json!({"type": "FeatureCollection", "features": features}).to_string())
}

/// mu per survey segment against chainage, with its 95 % interval as bars
/// (one series per velocity), MPD on the second axis, the threshold line,
/// flagged segments marked (a ring: below the threshold; filled red:
/// certainly below).
pub fn road(doc: &ResultDocument, threshold: Option<f64>) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (W, H)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let segs = &doc.segments;
        let (x0, x1) = range(
            segs.iter()
                .flat_map(|g| [g.start_chainage_m, g.end_chainage_m]),
        );
        let stats = |r: &crate::SegmentVelocityDocument| r.sampling.mu.clone();
        let (_, hi) = range(
            segs.iter()
                .flat_map(|g| g.results.iter())
                .filter_map(stats)
                .map(|m| m.ci95.map_or(m.mean, |c| c[1]))
                .chain(threshold),
        );
        let (_, mpd_hi) = range(segs.iter().filter_map(|g| g.mpd_mm));
        let mut chart = ChartBuilder::on(&root)
            .caption("Grip along the road", ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .right_y_label_area_size(60)
            .build_cartesian_2d(x0..x1, 0.0..hi.max(1e-6))
            .map_err(err)?
            .set_secondary_coord(x0..x1, 0.0..mpd_hi.max(1e-3));
        chart
            .configure_mesh()
            .x_desc("chainage (m)")
            .y_desc("mu (-), mean of the segment's patches, 95 % interval")
            .draw()
            .map_err(err)?;
        chart
            .configure_secondary_axes()
            .y_desc("MPD (mm)")
            .draw()
            .map_err(err)?;
        let grey = RGBColor(120, 120, 120);
        let mpd: Vec<(f64, f64)> = segs
            .iter()
            .filter_map(|g| {
                g.mpd_mm
                    .map(|m| (0.5 * (g.start_chainage_m + g.end_chainage_m), m))
            })
            .collect();
        chart
            .draw_secondary_series(LineSeries::new(mpd.clone(), grey.stroke_width(1)))
            .map_err(err)?
            .label("MPD")
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], grey.stroke_width(1)));
        chart
            .draw_secondary_series(mpd.iter().map(|&p| Cross::new(p, 4, grey)))
            .map_err(err)?;
        let nv = segs.first().map_or(0, |g| g.results.len());
        for v in 0..nv {
            let c = palette(v);
            let pts: Vec<(f64, PatchStats, bool, bool)> = segs
                .iter()
                .filter_map(|g| {
                    let r = g.results.get(v)?;
                    let m = r.sampling.mu.clone()?;
                    Some((
                        0.5 * (g.start_chainage_m + g.end_chainage_m),
                        m,
                        r.sampling.flagged == Some(true),
                        r.sampling.flagged_certain == Some(true),
                    ))
                })
                .collect();
            let label = segs[0].results[v].velocity_m_s;
            chart
                .draw_series(LineSeries::new(
                    pts.iter().map(|(x, m, ..)| (*x, m.mean)),
                    c.stroke_width(2),
                ))
                .map_err(err)?
                .label(format!("mu at {label} m/s"))
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], c.stroke_width(2)));
            chart
                .draw_series(pts.iter().filter_map(|(x, m, ..)| {
                    m.ci95
                        .map(|ci| PathElement::new([(*x, ci[0]), (*x, ci[1])], c.stroke_width(1)))
                }))
                .map_err(err)?;
            chart
                .draw_series(pts.iter().map(|(x, m, flagged, certain)| {
                    let style = if *certain {
                        RED.filled()
                    } else if *flagged {
                        RED.stroke_width(2)
                    } else {
                        c.filled()
                    };
                    Circle::new((*x, m.mean), 4, style)
                }))
                .map_err(err)?;
        }
        if let Some(t) = threshold {
            chart
                .draw_series(LineSeries::new([(x0, t), (x1, t)], RED.stroke_width(1)))
                .map_err(err)?
                .label(format!("threshold {t}"))
                .legend(move |(x, y)| PathElement::new([(x, y), (x + 20, y)], RED.stroke_width(1)));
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

/// Each velocity's patch values (mu per patch, dots) with their mean and
/// 95 % interval (bar): how much one pavement's patches differ.
pub fn spread(doc: &ResultDocument) -> Result<String, PlotError> {
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (W, H)).into_drawing_area();
        root.fill(&WHITE).map_err(err)?;
        let nv = doc.results.len();
        let patches = |v: usize| -> Vec<f64> {
            let from_segments: Vec<f64> = doc
                .segments
                .iter()
                .filter_map(|g| g.results.get(v))
                .flat_map(|r| r.sampling.patches.iter().filter_map(|p| p.mu))
                .collect();
            if doc.segments.is_empty() {
                doc.results[v]
                    .sampling
                    .patches
                    .iter()
                    .filter_map(|p| p.mu)
                    .collect()
            } else {
                from_segments
            }
        };
        let (_, hi) = range((0..nv).flat_map(patches));
        let mut chart = ChartBuilder::on(&root)
            .caption("Patch spread per velocity", ("sans-serif", 22))
            .margin(12)
            .x_label_area_size(45)
            .y_label_area_size(60)
            .build_cartesian_2d(-0.5..(nv as f64 - 0.5).max(0.5), 0.0..hi.max(1e-6))
            .map_err(err)?;
        let labels: Vec<String> = doc
            .results
            .iter()
            .map(|r| format!("{} m/s", r.velocity_m_s))
            .collect();
        chart
            .configure_mesh()
            .x_labels(nv.max(1))
            .x_label_formatter(&|x| {
                let i = x.round();
                if (x - i).abs() < 1e-6 && i >= 0.0 {
                    labels.get(i as usize).cloned().unwrap_or_default()
                } else {
                    String::new()
                }
            })
            .x_desc("velocity")
            .y_desc("mu (-) per patch; mean and 95 % interval")
            .draw()
            .map_err(err)?;
        for v in 0..nv {
            let c = palette(v);
            let mu = patches(v);
            let n = mu.len().max(1) as f64;
            chart
                .draw_series(mu.iter().enumerate().map(|(k, &m)| {
                    // Spread the dots sideways so equal values stay visible.
                    let dx = 0.25 * ((k as f64 + 0.5) / n - 0.5);
                    Circle::new((v as f64 + dx, m), 3, c.mix(0.7).filled())
                }))
                .map_err(err)?;
            let stats = if doc.segments.is_empty() {
                doc.results[v].sampling.mu.clone()
            } else {
                (!mu.is_empty()).then(|| PatchStats::of(&mu))
            };
            if let Some(s) = stats {
                if let Some(ci) = s.ci95 {
                    chart
                        .draw_series([PathElement::new(
                            [(v as f64 + 0.3, ci[0]), (v as f64 + 0.3, ci[1])],
                            BLACK.stroke_width(2),
                        )])
                        .map_err(err)?;
                }
                chart
                    .draw_series([Circle::new((v as f64 + 0.3, s.mean), 5, BLACK.filled())])
                    .map_err(err)?;
            }
        }
        root.present().map_err(err)?;
    }
    Ok(svg)
}
