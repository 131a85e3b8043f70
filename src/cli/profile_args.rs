//! The profile flags shared by `texture`, `persson` and `simulate`.

use super::read_file;
use anyhow::{anyhow, Context as _};
use clap::Args;
use std::path::Path;
use wetgrip_core::{
    example, read_profile, Format, MpdSettings, ReadOptions, TextureSettings, Unit,
};

/// The arguments.
#[derive(Args)]
pub struct ProfileArgs {
    /// Unit of heights (and distances) when the file does not say: m, mm, um.
    #[arg(long)]
    pub unit: Option<String>,
    /// Sample spacing in mm, for a one-column CSV of heights.
    #[arg(long)]
    pub spacing_mm: Option<f64>,
    /// File format (default: detected): csv, json, captif, erd.
    #[arg(long)]
    pub format: Option<String>,
    /// Keep distances >= this (mm, in the file's distances).
    #[arg(long)]
    pub crop_start_mm: Option<f64>,
    /// Keep distances < this (mm).
    #[arg(long)]
    pub crop_end_mm: Option<f64>,
    /// Spike threshold factor of the MPD procedure (default: ISO 13473-1's 3; 6 for
    /// the built-in example, as the CAPTIF device uses).
    #[arg(long)]
    pub spike_alpha: Option<f64>,
}

impl ProfileArgs {
    pub fn read_options(&self) -> anyhow::Result<ReadOptions> {
        let unit = match &self.unit {
            Some(u) => Some(
                Unit::parse(u)
                    .ok_or_else(|| anyhow!("--unit: '{u}' is not one of {}", Unit::ALLOWED))?,
            ),
            None => None,
        };
        let format =
            match &self.format {
                Some(f) => Some(Format::parse(f).ok_or_else(|| {
                    anyhow!("--format: '{f}' is not one of csv, json, captif, erd")
                })?),
                None => None,
            };
        Ok(ReadOptions {
            format,
            unit,
            spacing_m: self.spacing_mm.map(|s| s * 1e-3),
            channel: None,
        })
    }

    /// Texture settings from the flags; the built-in example brings its own
    /// crop and spike alpha unless the flags say otherwise.
    pub fn settings(&self, example: bool) -> TextureSettings {
        let (crop, alpha) = if example {
            (Some(example::CROP_M), example::SPIKE_ALPHA)
        } else {
            (None, MpdSettings::default().spike_alpha)
        };
        let mut s = TextureSettings {
            crop_start_m: self.crop_start_mm.map(|v| v * 1e-3).or(crop.map(|c| c.0)),
            crop_end_m: self.crop_end_mm.map(|v| v * 1e-3).or(crop.map(|c| c.1)),
            ..Default::default()
        };
        s.mpd.spike_alpha = self.spike_alpha.unwrap_or(alpha);
        s
    }

    /// The profile at `path`, or the built-in example.
    pub fn load(
        &self,
        path: Option<&Path>,
    ) -> anyhow::Result<(wetgrip_core::Profile, TextureSettings, String)> {
        match path {
            None => Ok((
                example::profile(),
                self.settings(true),
                format!("built-in example {}", example::NAME),
            )),
            Some(path) => {
                let bytes = read_file(path)?;
                let p = read_profile(&bytes, &self.read_options()?)
                    .with_context(|| path.display().to_string())?;
                Ok((p, self.settings(false), path.display().to_string()))
            }
        }
    }
}
