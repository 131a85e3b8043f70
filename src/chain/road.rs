//! The texture under the chain: heights at the EREs, moved by the sliding.

use super::ChainError;
use crate::texture::PreparedProfile;

/// Road heights on a uniform grid of the per-step shift, from the contact
/// window's start.
#[derive(Debug, Clone)]
pub struct Road {
    grid: Vec<f64>,
    step_m: f64,
    /// ERE spacing in grid steps.
    stride: f64,
    periodic: bool,
}

impl Road {
    /// Samples `profile` from `offset_m` over `length_m` at spacing `step_m`
    /// (the texture's shift per friction step), for EREs `dx_m` apart.
    /// With `periodic`, the profile wraps (its length is one period).
    pub fn new(
        profile: &PreparedProfile,
        offset_m: f64,
        length_m: f64,
        step_m: f64,
        dx_m: f64,
        periodic: bool,
    ) -> Result<Road, ChainError> {
        let available = profile.length_m();
        if !periodic && offset_m + length_m > available * (1.0 + 1e-12) + 1e-12 {
            return Err(ChainError::ProfileTooShort {
                needed_mm: (offset_m + length_m) * 1e3,
                available_mm: available * 1e3,
            });
        }
        let count = (length_m / step_m).ceil() as usize + 2;
        // A periodic profile's samples span one period less one spacing; the
        // wrap interval joins the last sample to the first.
        let spacing = profile.mean_spacing_m();
        let period = available + spacing;
        let (h_first, h_last) = (profile.h_m[0], profile.h_m[profile.h_m.len() - 1]);
        let grid: Vec<f64> = (0..count)
            .map(|k| {
                let x = offset_m + k as f64 * step_m;
                if periodic {
                    let xp = x.rem_euclid(period);
                    if xp > available {
                        h_last + (h_first - h_last) * (xp - available) / spacing
                    } else {
                        profile.heights_at(&[xp])[0]
                    }
                } else {
                    profile.heights_at(&[x.min(available)])[0]
                }
            })
            .collect();
        Ok(Road {
            grid,
            step_m,
            stride: dx_m / step_m,
            periodic,
        })
    }

    /// Heights under the `out.len()` EREs after `shift_steps` friction steps, m.
    pub fn fill(&self, shift_steps: usize, out: &mut [f64]) {
        let rounded = self.stride.round();
        let n = self.grid.len();
        if (self.stride - rounded).abs() < 1e-9 {
            let s = rounded as usize;
            let last = out.len().saturating_sub(1) * s + shift_steps;
            if !self.periodic && last < n {
                // The common case: every ERE on the grid, no wrap.
                for (w, g) in out
                    .iter_mut()
                    .zip(self.grid[shift_steps..].iter().step_by(s))
                {
                    *w = *g;
                }
                return;
            }
            for (j, w) in out.iter_mut().enumerate() {
                let k = j * s + shift_steps;
                *w = self.grid[if self.periodic { k % n } else { k.min(n - 1) }];
            }
        } else {
            for (j, w) in out.iter_mut().enumerate() {
                let pos = j as f64 * self.stride + shift_steps as f64;
                // pos >= 0: truncation is floor, without a libm call per node.
                let k = pos as usize;
                let f = pos - k as f64;
                let a = self.grid[k.min(n - 1)];
                let b = self.grid[(k + 1).min(n - 1)];
                *w = a + f * (b - a);
            }
        }
    }

    /// Grid step, m.
    pub fn step_m(&self) -> f64 {
        self.step_m
    }
}
