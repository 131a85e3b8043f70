//! Readers for the profile formats road agencies and labs send (MODEL.md 1):
//! CSV, JSON, the CAPTIF stationary laser profilometer text, and ERD.
//!
//! Every reader takes bytes (no I/O) and returns a sorted [`Profile`] in
//! metres or a [`TextureError`] that says what was wrong and where.

use super::profile::{Profile, SourcedSample, Unit, MAX_SAMPLES};
use super::TextureError;

/// A profile file format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// Delimited text: one column of heights at a given spacing, or distance,height.
    Csv,
    /// `{"unit":"mm","spacing_mm":0.5,"heights":[...]}` or with `"x":[...]`.
    Json,
    /// The CAPTIF stationary laser profilometer format (`*****DATA*****`).
    Captif,
    /// The ERD text format (`ERDFILEV2.00` header, keyword lines, `END`, values).
    Erd,
}

impl Format {
    /// Parses `csv`, `json`, `captif`, `erd`.
    pub fn parse(s: &str) -> Option<Format> {
        match s.trim().to_ascii_lowercase().as_str() {
            "csv" | "text/csv" => Some(Format::Csv),
            "json" | "application/json" => Some(Format::Json),
            "captif" | "slp" => Some(Format::Captif),
            "erd" => Some(Format::Erd),
            _ => None,
        }
    }
}

/// What the caller knows about the upload that the file may not say.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct ReadOptions {
    /// Force a format instead of detecting it.
    pub format: Option<Format>,
    /// Unit of heights (and distances) when the file does not name one; default mm.
    pub unit: Option<Unit>,
    /// Sample spacing, m, for a one-column CSV (or to override a JSON's).
    pub spacing_m: Option<f64>,
    /// ERD channel to read, 1-based (default 1).
    pub channel: Option<usize>,
}

/// Guesses the format from the content.
pub fn detect_format(text: &str) -> Format {
    let head = text.trim_start_matches('\u{feff}').trim_start();
    if head.starts_with('{') {
        Format::Json
    } else if head.starts_with("ERDFILEV") {
        Format::Erd
    } else if text.lines().take(200).any(|l| l.trim() == "*****DATA*****") {
        Format::Captif
    } else {
        Format::Csv
    }
}

/// Reads a profile from the bytes of an upload.
pub fn read_profile(bytes: &[u8], opts: &ReadOptions) -> Result<Profile, TextureError> {
    let text = std::str::from_utf8(bytes).map_err(|e| {
        let before = &bytes[..e.valid_up_to()];
        let line = before.iter().filter(|&&b| b == b'\n').count() + 1;
        TextureError::Parse {
            line,
            column: 1,
            message: "the file is not UTF-8 text".into(),
        }
    })?;
    if text.trim().is_empty() {
        return Err(TextureError::Empty("the file holds no data".into()));
    }
    let text = text.trim_start_matches('\u{feff}');
    match opts.format.unwrap_or_else(|| detect_format(text)) {
        Format::Csv => read_csv(text, opts),
        Format::Json => read_json(text, opts),
        Format::Captif => read_captif(text, opts),
        Format::Erd => read_erd(text, opts),
    }
}

/// A height cell: a number, or a dropout (empty, NaN, NA). Infinite values are errors.
fn parse_height(cell: &str, line: usize, column: usize) -> Result<f64, TextureError> {
    let c = cell.trim();
    if c.is_empty() || c.eq_ignore_ascii_case("nan") || c.eq_ignore_ascii_case("na") {
        return Ok(f64::NAN);
    }
    parse_number(c, line, column, "height")
}

fn parse_number(cell: &str, line: usize, column: usize, what: &str) -> Result<f64, TextureError> {
    let c = cell.trim();
    let lower = c.to_ascii_lowercase();
    if lower.contains("inf") || lower.contains("nan") {
        return Err(TextureError::Parse {
            line,
            column,
            message: format!(
                "{what} '{c}' is not finite; only NaN or an empty cell marks a dropout"
            ),
        });
    }
    c.parse::<f64>().map_err(|_| TextureError::Parse {
        line,
        column,
        message: format!("{what} '{c}' is not a number"),
    })
}

fn check_size(count: usize) -> Result<(), TextureError> {
    if count > MAX_SAMPLES {
        Err(TextureError::TooLarge {
            got: count,
            max: MAX_SAMPLES,
        })
    } else {
        Ok(())
    }
}

#[derive(Clone, Copy)]
enum Sep {
    Comma,
    Semicolon,
    Tab,
    Whitespace,
}

fn split_cells(line: &str, sep: Sep) -> Vec<String> {
    match sep {
        Sep::Comma => line.split(',').map(str::to_string).collect(),
        // Semicolon files come from locales that write decimal commas.
        Sep::Semicolon => line.split(';').map(|c| c.replace(',', ".")).collect(),
        Sep::Tab => line.split('\t').map(str::to_string).collect(),
        Sep::Whitespace => line.split_whitespace().map(str::to_string).collect(),
    }
}

fn read_csv(text: &str, opts: &ReadOptions) -> Result<Profile, TextureError> {
    let unit = opts.unit.unwrap_or(Unit::Mm).to_m();
    let mut sep = None;
    let mut columns = 0usize;
    let mut header_seen = false;
    let mut samples: Vec<SourcedSample> = Vec::new();
    let mut heights: Vec<f64> = Vec::new();
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = raw.trim_end_matches('\r');
        if line.trim().is_empty() || line.trim_start().starts_with('#') {
            continue;
        }
        let s = *sep.get_or_insert_with(|| {
            if line.contains('\t') {
                Sep::Tab
            } else if line.contains(';') {
                Sep::Semicolon
            } else if line.contains(',') {
                Sep::Comma
            } else {
                Sep::Whitespace
            }
        });
        let cells = split_cells(line, s);
        if columns == 0 {
            let numeric = cells.iter().all(|c| {
                let t = c.trim();
                t.is_empty() || t.eq_ignore_ascii_case("nan") || t.parse::<f64>().is_ok()
            });
            if !numeric {
                if header_seen {
                    let (col, cell) = cells
                        .iter()
                        .enumerate()
                        .find(|(_, c)| c.trim().parse::<f64>().is_err())
                        .map(|(k, c)| (k + 1, c.trim().to_string()))
                        .unwrap_or((1, String::new()));
                    return Err(TextureError::Parse {
                        line: line_no,
                        column: col,
                        message: format!(
                            "'{cell}' is not a number (only the first line may be a header)"
                        ),
                    });
                }
                header_seen = true;
                continue;
            }
            columns = cells.len();
            if columns == 0 || columns > 2 {
                return Err(TextureError::Parse {
                    line: line_no,
                    column: columns.max(1),
                    message: format!(
                        "expected 1 column (heights) or 2 columns (distance, height), found {columns}"
                    ),
                });
            }
            if columns == 1 && opts.spacing_m.is_none() {
                return Err(TextureError::invalid(
                    "spacing_mm",
                    "a one-column CSV holds heights only: give the sample spacing",
                ));
            }
        }
        if cells.len() != columns {
            return Err(TextureError::Parse {
                line: line_no,
                column: cells.len().min(columns) + 1,
                message: format!(
                    "expected {columns} cell(s) as on the first data line, found {}",
                    cells.len()
                ),
            });
        }
        if columns == 1 {
            heights.push(parse_height(&cells[0], line_no, 1)? * unit);
            check_size(heights.len())?;
        } else {
            let x = parse_number(&cells[0], line_no, 1, "distance")?;
            let h = parse_height(&cells[1], line_no, 2)?;
            samples.push(SourcedSample {
                x_m: x * unit,
                h_m: h * unit,
                line: line_no,
            });
            check_size(samples.len())?;
        }
    }
    match columns {
        0 => Err(TextureError::Empty("the CSV holds no data lines".into())),
        1 => Profile::uniform(opts.spacing_m.unwrap_or_default(), heights),
        _ => Profile::from_samples(samples),
    }
}

#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct JsonProfile {
    #[serde(default)]
    unit: Option<String>,
    #[serde(default)]
    spacing_mm: Option<f64>,
    #[serde(default)]
    spacing_m: Option<f64>,
    #[serde(default)]
    spacing_um: Option<f64>,
    #[serde(default)]
    x: Option<Vec<f64>>,
    heights: Vec<Option<f64>>,
    #[serde(default)]
    #[allow(dead_code)]
    name: Option<String>,
    #[serde(default)]
    #[allow(dead_code)]
    description: Option<String>,
}

fn read_json(text: &str, opts: &ReadOptions) -> Result<Profile, TextureError> {
    let doc: JsonProfile = serde_json::from_str(text).map_err(|e| TextureError::Parse {
        line: e.line(),
        column: e.column(),
        message: format!(
            "{e} (expected {{\"unit\":\"mm\",\"spacing_mm\":0.5,\"heights\":[...]}} or with \"x\":[...])"
        ),
    })?;
    let unit = match &doc.unit {
        Some(u) => Unit::parse(u).ok_or_else(|| {
            TextureError::invalid(
                "unit",
                format!("'{u}' is not a length unit; allowed: {}", Unit::ALLOWED),
            )
        })?,
        None => opts.unit.unwrap_or(Unit::Mm),
    };
    check_size(doc.heights.len())?;
    let heights: Vec<f64> = doc
        .heights
        .iter()
        .map(|h| h.map_or(f64::NAN, |v| v * unit.to_m()))
        .collect();
    if let Some(x) = doc.x {
        if doc.spacing_mm.is_some() || doc.spacing_m.is_some() || doc.spacing_um.is_some() {
            return Err(TextureError::invalid(
                "spacing_mm",
                "give either \"x\" or a spacing, not both",
            ));
        }
        let x_m = x.iter().map(|v| v * unit.to_m()).collect();
        return Profile::from_pairs(x_m, heights);
    }
    let spacing = opts
        .spacing_m
        .or(doc.spacing_mm.map(|s| s * 1e-3))
        .or(doc.spacing_m)
        .or(doc.spacing_um.map(|s| s * 1e-6))
        .ok_or_else(|| {
            TextureError::invalid(
                "spacing_mm",
                "a profile without \"x\" needs \"spacing_mm\" (or spacing_m, spacing_um)",
            )
        })?;
    Profile::uniform(spacing, heights)
}

/// Unit named in parentheses in a column header such as `Depth (mm)`.
fn unit_in_parens(s: &str) -> Option<Unit> {
    let open = s.find('(')?;
    let close = s[open..].find(')')? + open;
    Unit::parse(&s[open + 1..close])
}

fn read_captif(text: &str, opts: &ReadOptions) -> Result<Profile, TextureError> {
    let mut lines = text.lines().enumerate();
    let mut found = false;
    for (_, l) in lines.by_ref() {
        if l.trim() == "*****DATA*****" {
            found = true;
            break;
        }
    }
    if !found {
        return Err(TextureError::Format(
            "no '*****DATA*****' line: not a CAPTIF profilometer file".into(),
        ));
    }
    let (hline, header) = lines
        .next()
        .ok_or_else(|| TextureError::Empty("nothing after '*****DATA*****'".into()))?;
    let cols: Vec<&str> = header.split('\t').collect();
    if cols.len() < 3 || cols[0].trim().parse::<f64>().is_ok() {
        return Err(TextureError::Parse {
            line: hline + 1,
            column: 1,
            message: "expected the column header 'Data Point No:<TAB>Distance (mm)<TAB>Depth (mm)'"
                .into(),
        });
    }
    let xu = unit_in_parens(cols[1])
        .or(opts.unit)
        .unwrap_or(Unit::Mm)
        .to_m();
    let hu = unit_in_parens(cols[2])
        .or(opts.unit)
        .unwrap_or(Unit::Mm)
        .to_m();
    let mut samples = Vec::new();
    for (i, l) in lines {
        let line_no = i + 1;
        let l = l.trim_end_matches('\r');
        if l.trim().is_empty() {
            continue;
        }
        let cells: Vec<&str> = l.split('\t').collect();
        if cells.len() < 3 {
            return Err(TextureError::Parse {
                line: line_no,
                column: cells.len() + 1,
                message: format!(
                    "expected 3 tab-separated cells (point, distance, depth), found {}",
                    cells.len()
                ),
            });
        }
        let x = parse_number(cells[1], line_no, 2, "distance")?;
        let h = parse_height(cells[2], line_no, 3)?;
        samples.push(SourcedSample {
            x_m: x * xu,
            h_m: h * hu,
            line: line_no,
        });
        check_size(samples.len())?;
    }
    Profile::from_samples(samples)
}

fn read_erd(text: &str, opts: &ReadOptions) -> Result<Profile, TextureError> {
    let mut lines = text.lines().enumerate();
    let (_, first) = lines.next().unwrap_or((0, ""));
    if !first.trim().starts_with("ERDFILEV") {
        return Err(TextureError::Parse {
            line: 1,
            column: 1,
            message: "an ERD file starts with 'ERDFILEV2.00'".into(),
        });
    }
    let (i2, second) = lines.next().ok_or_else(|| {
        TextureError::Format(
            "ERD: the second line (channels, samples, ..., spacing) is missing".into(),
        )
    })?;
    let fields: Vec<&str> = second
        .split(',')
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .collect();
    let field = |k: usize, what: &str| -> Result<f64, TextureError> {
        let cell = fields.get(k).ok_or_else(|| TextureError::Parse {
            line: i2 + 1,
            column: k + 1,
            message: format!("ERD: field {} ({what}) is missing", k + 1),
        })?;
        parse_number(cell, i2 + 1, k + 1, what)
    };
    let nchan = field(0, "number of channels")?;
    let nsamp = field(1, "number of samples")?;
    let dx = field(5, "sample interval")?;
    if nchan < 1.0 || nchan.fract() != 0.0 {
        return Err(TextureError::Parse {
            line: i2 + 1,
            column: 1,
            message: format!("ERD: channel count must be a positive integer, got {nchan}"),
        });
    }
    if nsamp < 1.0 || nsamp.fract() != 0.0 {
        return Err(TextureError::Parse {
            line: i2 + 1,
            column: 2,
            message: format!("ERD: sample count must be a positive integer, got {nsamp}"),
        });
    }
    let (nchan, nsamp) = (nchan as usize, nsamp as usize);
    check_size(nsamp)?;
    let channel = opts.channel.unwrap_or(1);
    if channel == 0 || channel > nchan {
        return Err(TextureError::invalid(
            "channel",
            format!("must be 1..={nchan}, got {channel}"),
        ));
    }
    let mut x_unit = None;
    let mut h_unit = None;
    let mut ended = false;
    for (_, l) in lines.by_ref() {
        let t = l.trim_end_matches('\r');
        if t.trim() == "END" {
            ended = true;
            break;
        }
        if let Some(rest) = t.strip_prefix("XUNITS") {
            x_unit = Unit::parse(rest.trim());
        } else if let Some(rest) = t.strip_prefix("UNITSNAM") {
            // Eight-character fields, one per channel.
            let chars: Vec<char> = rest.chars().collect();
            let f: String = chars.iter().skip((channel - 1) * 8).take(8).collect();
            h_unit = Unit::parse(f.trim()).or_else(|| {
                rest.split_whitespace()
                    .nth(channel - 1)
                    .and_then(Unit::parse)
            });
        }
    }
    if !ended {
        return Err(TextureError::Format(
            "ERD: no 'END' line closes the header".into(),
        ));
    }
    let h_unit = h_unit.or(opts.unit).unwrap_or(Unit::Mm).to_m();
    let x_unit = x_unit.or(opts.unit).unwrap_or(Unit::Mm).to_m();
    let mut heights = Vec::with_capacity(nsamp);
    let mut k = 0usize;
    for (i, l) in lines {
        for (c, tok) in l
            .split(|ch: char| ch == ',' || ch.is_whitespace())
            .filter(|s| !s.is_empty())
            .enumerate()
        {
            if k % nchan == channel - 1 {
                heights.push(parse_height(tok, i + 1, c + 1)? * h_unit);
            }
            k += 1;
        }
    }
    if heights.len() < nsamp {
        return Err(TextureError::Format(format!(
            "ERD: the header announces {nsamp} samples of {nchan} channel(s), the file holds {}",
            heights.len()
        )));
    }
    heights.truncate(nsamp);
    Profile::uniform(dx * x_unit, heights)
}

/// Reads a measured isotropic 2D spectrum: CSV of `q_per_m,c2d_m4` (comma,
/// semicolon, tab or whitespace separated; a header line and `#` comments allowed).
pub fn read_psd_csv(bytes: &[u8]) -> Result<super::spectrum::TabulatedSpectrum2d, TextureError> {
    let text = std::str::from_utf8(bytes)
        .map_err(|_| TextureError::Format("the spectrum file is not UTF-8 text".into()))?;
    let mut q = Vec::new();
    let mut c = Vec::new();
    let mut first = true;
    for (i, raw) in text.lines().enumerate() {
        let line = raw.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let cells: Vec<&str> = line
            .split(|ch: char| ch == ',' || ch == ';' || ch.is_whitespace())
            .filter(|s| !s.is_empty())
            .collect();
        if first && cells.iter().any(|c| c.parse::<f64>().is_err()) {
            first = false;
            continue;
        }
        first = false;
        if cells.len() != 2 {
            return Err(TextureError::Parse {
                line: i + 1,
                column: cells.len().min(2) + 1,
                message: format!("expected 2 cells (q_per_m, c2d_m4), found {}", cells.len()),
            });
        }
        q.push(parse_number(cells[0], i + 1, 1, "q_per_m")?);
        c.push(parse_number(cells[1], i + 1, 2, "c2d_m4")?);
        check_size(q.len())?;
    }
    if q.is_empty() {
        return Err(TextureError::Empty(
            "the spectrum file holds no rows".into(),
        ));
    }
    super::spectrum::TabulatedSpectrum2d::new(&q, &c)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(s: &str, o: ReadOptions) -> Result<Profile, TextureError> {
        read_profile(s.as_bytes(), &o)
    }

    #[test]
    fn csv_two_columns_with_header_and_separators() {
        for text in [
            "distance,height\n0,1\n0.5,2\n1.0,3\n",
            "0;1\n0,5;2\n1,0;3\n",
            "0\t1\n0.5\t2\n1.0\t3\n",
            "# comment\n0 1\n0.5  2\n1.0 3\n",
        ] {
            let p = read(text, ReadOptions::default()).unwrap();
            assert_eq!(p.len(), 3, "{text}");
            assert!((p.x_m[1] - 0.5e-3).abs() < 1e-15);
            assert!((p.h_m[2] - 3e-3).abs() < 1e-15);
        }
    }

    #[test]
    fn csv_one_column_needs_spacing() {
        let e = read("1\n2\n3\n", ReadOptions::default()).unwrap_err();
        assert!(matches!(e, TextureError::Invalid { ref field, .. } if field == "spacing_mm"));
        let p = read(
            "1\n\n2\nNaN\n3\n",
            ReadOptions {
                spacing_m: Some(1e-4),
                unit: Some(Unit::Um),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(p.len(), 4);
        assert!(p.h_m[2].is_nan());
        assert!((p.h_m[3] - 3e-6).abs() < 1e-18);
        assert!((p.x_m[3] - 3e-4).abs() < 1e-15);
    }

    #[test]
    fn csv_errors_say_where() {
        let e = read("x,h\n0,1\n1,abc\n", ReadOptions::default()).unwrap_err();
        assert_eq!(
            e,
            TextureError::Parse {
                line: 3,
                column: 2,
                message: "height 'abc' is not a number".into()
            }
        );
        let e = read("0,1\n1,inf\n", ReadOptions::default()).unwrap_err();
        assert!(
            matches!(
                e,
                TextureError::Parse {
                    line: 2,
                    column: 2,
                    ..
                }
            ),
            "{e}"
        );
        let e = read("0,1\n1,2,3\n", ReadOptions::default()).unwrap_err();
        assert!(matches!(e, TextureError::Parse { line: 2, .. }), "{e}");
        let e = read("0,1\n", ReadOptions::default()).unwrap_err();
        assert!(matches!(e, TextureError::TooFewSamples { got: 1, need: 2 }));
        assert!(matches!(
            read("", ReadOptions::default()),
            Err(TextureError::Empty(_))
        ));
        let e = read("0,1\n1,2\n1,3\n", ReadOptions::default()).unwrap_err();
        assert!(matches!(
            e,
            TextureError::DuplicateDistance {
                first_line: 2,
                second_line: 3,
                ..
            }
        ));
    }

    #[test]
    fn json_both_shapes() {
        let p = read(
            r#"{"unit":"mm","spacing_mm":0.5,"heights":[1,null,3]}"#,
            ReadOptions::default(),
        )
        .unwrap();
        assert_eq!(p.len(), 3);
        assert!(p.h_m[1].is_nan());
        assert!((p.x_m[2] - 1e-3).abs() < 1e-15);
        let p = read(
            r#"{"unit":"um","x":[2,0,1],"heights":[3,1,2]}"#,
            ReadOptions::default(),
        )
        .unwrap();
        assert_eq!(p.h_m, vec![1e-6, 2e-6, 3e-6]);
        let e = read(r#"{"unit":"mm","heights":[1,2]}"#, ReadOptions::default()).unwrap_err();
        assert!(matches!(e, TextureError::Invalid { .. }));
        let e = read(
            "{\"unit\":\"mm\",\n\"heigths\":[1,2]}",
            ReadOptions::default(),
        )
        .unwrap_err();
        assert!(matches!(e, TextureError::Parse { line: 2, .. }), "{e}");
        let e = read(
            r#"{"unit":"furlong","spacing_mm":1,"heights":[1,2]}"#,
            ReadOptions::default(),
        )
        .unwrap_err();
        assert!(e.to_string().contains("furlong"));
    }

    #[test]
    fn captif_format_unsorted_with_nan() {
        let text = "Road Name\tCAPTIF\t\nRef Station\t0\t\n*****DATA*****\t\t\nData Point No:\tDistance (mm)\tDepth (mm)\n1.000\t0.000\t-3.0\n3.000\t0.075\tNaN\n2.000\t0.037\t-2.9\n";
        assert_eq!(detect_format(text), Format::Captif);
        let p = read(text, ReadOptions::default()).unwrap();
        assert_eq!(p.len(), 3);
        assert!((p.x_m[1] - 0.037e-3).abs() < 1e-15);
        assert!((p.h_m[1] + 2.9e-3).abs() < 1e-15);
        assert!(p.h_m[2].is_nan());
        let bad = "*****DATA*****\nData Point No:\tDistance (mm)\tDepth (mm)\n1\t0.0\t1\n2\tx\t1\n";
        assert!(matches!(
            read(bad, ReadOptions::default()),
            Err(TextureError::Parse {
                line: 4,
                column: 2,
                ..
            })
        ));
    }

    #[test]
    fn erd_format() {
        let text = "ERDFILEV2.00\n      2,      4,     -1,      1,      5,       0.2500,     -1,\nTITLE   test\nUNITSNAMmm      in      \nXUNITS  mm\nEND\n 1.0 10.0\n 2.0 20.0\n 3.0, 30.0\n NaN 40.0\n";
        assert_eq!(detect_format(text), Format::Erd);
        let p = read(text, ReadOptions::default()).unwrap();
        assert_eq!(p.len(), 4);
        assert!((p.x_m[3] - 0.75e-3).abs() < 1e-15);
        assert!((p.h_m[2] - 3e-3).abs() < 1e-15);
        assert!(p.h_m[3].is_nan());
        let p2 = read(
            text,
            ReadOptions {
                channel: Some(2),
                ..Default::default()
            },
        )
        .unwrap();
        assert!((p2.h_m[0] - 10.0 * 0.0254).abs() < 1e-12);
        let short = "ERDFILEV2.00\n1, 5, -1, 1, 5, 0.25, -1\nEND\n1\n2\n";
        assert!(read(short, ReadOptions::default())
            .unwrap_err()
            .to_string()
            .contains("announces 5"));
    }

    #[test]
    fn psd_csv_reads_and_rejects() {
        let t = read_psd_csv(b"# lab spectrum\nq_per_m,c2d_m4\n100,1e-12\n1000,1e-16\n").unwrap();
        use super::super::spectrum::IsotropicSpectrum;
        assert_eq!(t.q_range(), Some((100.0, 1000.0)));
        let e = read_psd_csv(b"100,1e-12\n1000,x\n").unwrap_err();
        assert!(
            matches!(
                e,
                TextureError::Parse {
                    line: 2,
                    column: 2,
                    ..
                }
            ),
            "{e}"
        );
        assert!(read_psd_csv(b"100,1e-12\n50,1e-16\n").is_err());
    }

    #[test]
    fn real_captif_file_reads() {
        let bytes =
            include_bytes!("../../../../data/profiles/captif/20211011_aylesbury_dec_station_0.dat");
        let p = read_profile(bytes, &ReadOptions::default()).unwrap();
        assert_eq!(p.len(), 51_067);
        assert!(p.x_m.windows(2).all(|w| w[0] < w[1]));
    }
}
