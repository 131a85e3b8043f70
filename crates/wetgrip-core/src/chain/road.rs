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
    base: std::sync::OnceLock<Vec<(u32, f64)>>,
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
        // One resampling over all the grid's positions: it walks the profile
        // forward from the last point (a call per point walked it from the
        // start each time, quadratic in the window's offset).
        let positions: Vec<f64> = (0..count)
            .map(|k| {
                let x = offset_m + k as f64 * step_m;
                if periodic {
                    x.rem_euclid(period)
                } else {
                    x.min(available)
                }
            })
            .collect();
        let mut grid = profile.heights_at(&positions);
        if periodic {
            for (h, &xp) in grid.iter_mut().zip(&positions) {
                if xp > available {
                    *h = h_last + (h_first - h_last) * (xp - available) / spacing;
                }
            }
        }
        Ok(Road {
            grid,
            step_m,
            stride: dx_m / step_m,
            periodic,
            base: std::sync::OnceLock::new(),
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
                // The common case: every ERE on the grid, no wrap (in
                // chunks of the stride: a step_by iterator took eleven
                // instructions a node).
                let g = &self.grid[shift_steps..];
                if s == 0 {
                    out.fill(g[0]);
                    return;
                }
                for (w, c) in out.iter_mut().zip(g.chunks(s)) {
                    *w = c[0];
                }
                return;
            }
            for (j, w) in out.iter_mut().enumerate() {
                let k = j * s + shift_steps;
                *w = self.grid[if self.periodic { k % n } else { k.min(n - 1) }];
            }
        } else {
            // Node j sits at grid position j stride + k: its cell is
            // floor(j stride) + k and its weight in the cell the fraction
            // of j stride, the same for every step.
            let last = cell_of(out.len().saturating_sub(1), self.stride).0 + shift_steps + 1;
            if !self.periodic && last < n {
                let g = &self.grid[shift_steps..];
                #[cfg(target_arch = "x86_64")]
                // (Its cells are 32-bit integers in lanes.)
                if self.stride.floor() == 2.0
                    && g.len() <= i32::MAX as usize
                    && super::passes::simd()
                {
                    // SAFETY: AVX is present.
                    unsafe { fill_two_avx(g, self.stride, out) };
                    return;
                }
                let base = self.base(out.len());
                for (w, &(k, f)) in out.iter_mut().zip(base.iter()) {
                    *w = lerp(g[k as usize], g[k as usize + 1], f);
                }
                return;
            }
            let base = self.base(out.len());
            for (w, &(k, f)) in out.iter_mut().zip(base.iter()) {
                let k = k as usize + shift_steps;
                *w = lerp(self.grid[k.min(n - 1)], self.grid[(k + 1).min(n - 1)], f);
            }
        }
    }

    /// Cell and weight of the first `nodes` nodes at shift 0 (computed once).
    fn base(&self, nodes: usize) -> &[(u32, f64)] {
        let base = self.base.get_or_init(|| {
            (0..nodes)
                .map(|j| {
                    let (k, f) = cell_of(j, self.stride);
                    (k as u32, f)
                })
                .collect()
        });
        assert!(base.len() >= nodes, "one road serves one chain");
        &base[..nodes]
    }

    /// Grid step, m.
    pub fn step_m(&self) -> f64 {
        self.step_m
    }
}

/// The height a fraction `f` of the way from `a` to `b` (m): `Road::fill`'s
/// interpolation in a cell (`fill_two_avx` makes its operations in lanes).
#[inline(always)]
fn lerp(a: f64, b: f64, f: f64) -> f64 {
    a + f * (b - a)
}

/// Node `j`'s cell at shift 0 for EREs `stride` grid steps apart, the
/// floor of its position j stride (truncation, as it is >= 0), and its
/// weight in the cell, the position less the cell.
#[inline(always)]
fn cell_of(j: usize, stride: f64) -> (usize, f64) {
    let pos = j as f64 * stride;
    let k = pos as usize;
    (k, pos - k as f64)
}

/// [`Road::fill`]'s interpolation where the stride is between 2 and 3 grid
/// steps (the defaults': 2.00046), four nodes to a register: nodes j..j + 4
/// whose cells are k, k + 2, k + 4, k + 6 read their two heights from the
/// eight grid values from k on, split into even and odd ones; the others
/// (where a cell is 3 past the last) go one by one. The positions and
/// weights are computed in lanes, not read from [`Road::base`] (at the
/// defaults that table is 480 kB a step, more than the heights it
/// weighs): the same operations per node, so the same heights.
///
/// # Safety
/// The CPU must have AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn fill_two_avx(g: &[f64], stride: f64, out: &mut [f64]) {
    use std::arch::x86_64::*;
    let nodes = out.len();
    let (vs, one, four) = (
        _mm256_set1_pd(stride),
        _mm256_set1_pd(1.0),
        _mm256_set1_pd(4.0),
    );
    // Nodes j..j + 4 as doubles (integers: every sum exact).
    let mut jv = _mm256_set_pd(3.0, 2.0, 1.0, 0.0);
    let mut j = 0;
    while j < nodes {
        // The four nodes' positions, and their cells as 32-bit integers
        // (the caller keeps the grid within i32::MAX, and a node in range
        // has its cell in the grid; lanes past the last node are not used).
        let pos = _mm256_mul_pd(jv, vs);
        let cells = _mm256_cvttpd_epi32(pos);
        let (k, k3) = (
            _mm_cvtsi128_si32(cells) as u32 as usize,
            _mm_extract_epi32::<3>(cells) as u32 as usize,
        );
        // The caller checked the last node's k + 1 < g.len(): four evenly
        // spaced cells from k reach k + 7 only if the fourth node is in range.
        if j + 4 <= nodes && k3 == k + 6 && k + 8 <= g.len() {
            // SAFETY: AVX is present; g[k..k + 8] is in range (checked).
            unsafe {
                let v0 = _mm256_loadu_pd(g.as_ptr().add(k));
                let v1 = _mm256_loadu_pd(g.as_ptr().add(k + 4));
                let t0 = _mm256_permute2f128_pd::<0x20>(v0, v1);
                let t1 = _mm256_permute2f128_pd::<0x31>(v0, v1);
                let (a, b) = (_mm256_unpacklo_pd(t0, t1), _mm256_unpackhi_pd(t0, t1));
                // The weights: j stride less its floor (the cell as a double).
                let floor = _mm256_round_pd::<{ _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC }>(pos);
                let f = _mm256_sub_pd(pos, floor);
                let w = _mm256_add_pd(a, _mm256_mul_pd(f, _mm256_sub_pd(b, a)));
                _mm256_storeu_pd(out.as_mut_ptr().add(j), w);
            }
            j += 4;
            jv = _mm256_add_pd(jv, four);
        } else {
            let (k, f) = cell_of(j, stride);
            out[j] = lerp(g[k], g[k + 1], f);
            j += 1;
            jv = _mm256_add_pd(jv, one);
        }
    }
}

#[cfg(test)]
mod tests;
