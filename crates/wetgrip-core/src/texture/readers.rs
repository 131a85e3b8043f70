//! Readers for the profile formats road agencies and labs send (MODEL.md 1):
//! CSV, JSON, the CAPTIF stationary laser profilometer text, and ERD.
//!
//! Every reader takes bytes (no I/O) and returns a sorted [`Profile`] in
//! metres or a [`TextureError`] that says what was wrong and where.

use super::profile::{Profile, SampleColumns, Unit, MAX_SAMPLES};
use super::TextureError;
use std::borrow::Cow;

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
    let has = |word: &[u8]| {
        c.as_bytes()
            .windows(3)
            .any(|w| w.eq_ignore_ascii_case(word))
    };
    if has(b"inf") || has(b"nan") {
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

/// Splits `line` into `cells` (cleared first; kept across lines so that a
/// long file does not allocate per line).
fn split_cells<'a>(line: &'a str, sep: Sep, cells: &mut Vec<Cow<'a, str>>) {
    cells.clear();
    match sep {
        Sep::Comma => cells.extend(line.split(',').map(Cow::Borrowed)),
        // Semicolon files come from locales that write decimal commas.
        Sep::Semicolon => cells.extend(line.split(';').map(|c| {
            if c.contains(',') {
                Cow::Owned(c.replace(',', "."))
            } else {
                Cow::Borrowed(c)
            }
        })),
        Sep::Tab => cells.extend(line.split('\t').map(Cow::Borrowed)),
        Sep::Whitespace => cells.extend(line.split_whitespace().map(Cow::Borrowed)),
    }
}

/// Whether the CSV reader skips `line`: blank, or a comment.
fn skipped(line: &str) -> bool {
    let t = line.trim();
    t.is_empty() || t.starts_with('#')
}

/// Lines of `text` the CSV reader does not skip: at most one sample each
/// (a header, or a dropout written `NaN` with no digit, is one of them).
fn sample_lines(text: &str) -> usize {
    text.lines().filter(|l| !skipped(l)).count()
}

fn read_csv(text: &str, opts: &ReadOptions) -> Result<Profile, TextureError> {
    let unit = opts.unit.unwrap_or(Unit::Mm).to_m();
    let mut sep = None;
    let mut columns = 0usize;
    let mut header_seen = false;
    // Reserved once from the count of lines the loop reads (the most
    // samples the file can give; blank or comment-only lines reserve
    // nothing): a growing vector of a long line would hold up to twice its
    // size while it doubles.
    let lines = sample_lines(text);
    let mut samples = SampleColumns::with_capacity(0);
    let mut heights: Vec<f64> = Vec::new();
    let mut cells: Vec<Cow<str>> = Vec::with_capacity(4);
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = raw.trim_end_matches('\r');
        if skipped(line) {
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
        split_cells(line, s, &mut cells);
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
            if columns == 1 {
                heights.reserve_exact(lines.min(MAX_SAMPLES + 1));
            } else {
                samples = SampleColumns::with_capacity(lines);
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
            samples.push(x * unit, h * unit, line_no);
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
    let mut samples = SampleColumns::with_capacity(0);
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
        samples.push(x * xu, h * hu, line_no);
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
mod tests;
