//! The flash-layer temperature of each ERE (MODEL.md 3, option `thermal`):
//! heated by its dissipation, relaxing toward T0, its arm coefficients
//! moved to its temperature bin.

use super::model::ChainModel;
use super::state::Chain;
use super::table::ArmTable;
use super::{ChainSettings, Conditions};

/// The per-ERE temperature model (MODEL.md 3, flash layer).
pub(super) struct Thermal {
    on: bool,
    t0_k: f64,
    /// rho c_p dx b d_h, J/K per ERE.
    heat_capacity: f64,
    /// tau_th, s.
    tau_s: f64,
    /// The rubber's highest temperature, K: a flash temperature above it
    /// ends the run (it also bounds the arm table's rows).
    t_max_k: f64,
}

/// A flash temperature that left the rubber's range, K.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct TooHot(pub(super) f64);

impl Thermal {
    pub(super) fn new(model: &ChainModel, s: &ChainSettings, c: &Conditions) -> Thermal {
        let m = &model.material;
        let rho_cp = m.density_kg_m3() * m.specific_heat_j_kg_k();
        let kappa = m.conductivity_w_m_k();
        let t_c = s.contact_length_m() / c.velocity_m_s;
        let d_h = s
            .thermal_layer_m
            .unwrap_or_else(|| (kappa * t_c / rho_cp).sqrt());
        Thermal {
            on: s.thermal,
            t0_k: c.temperature_k,
            heat_capacity: rho_cp * s.spacing_m * d_h,
            tau_s: d_h * d_h * rho_cp / kappa,
            t_max_k: m.temperature_range_k().1,
        }
    }

    /// Heats each ERE by its share of the step's dissipation, relaxes it
    /// toward T0, and moves columns and links whose temperature bin changed
    /// onto their new arm coefficients. An ERE hotter than the rubber's
    /// range (or not finite) stops the update with the first such
    /// temperature, before any bin moves or table row is made for it.
    pub(super) fn apply(
        &self,
        chain: &mut Chain,
        model: &ChainModel,
        table: &mut ArmTable,
        dt: f64,
    ) -> Result<(), TooHot> {
        if !self.on {
            return Ok(());
        }
        #[cfg(target_arch = "x86_64")]
        if super::passes::simd() {
            // SAFETY: AVX and FMA are present.
            return unsafe { self.apply_avx(chain, model, table, dt) };
        }
        self.apply_with(chain, model, table, dt, false)
    }

    /// [`Thermal::apply`] compiled for AVX and FMA (the compiler's loops
    /// four wide, the same operations: the same numbers).
    ///
    /// # Safety
    /// The CPU must have AVX and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx,fma")]
    unsafe fn apply_avx(
        &self,
        chain: &mut Chain,
        model: &ChainModel,
        table: &mut ArmTable,
        dt: f64,
    ) -> Result<(), TooHot> {
        self.apply_with(chain, model, table, dt, true)
    }

    /// [`Thermal::apply`]'s body, thermal on (`simd`: the bins in AVX
    /// registers, only where the CPU has AVX).
    #[inline(always)]
    fn apply_with(
        &self,
        chain: &mut Chain,
        model: &ChainModel,
        table: &mut ArmTable,
        dt: f64,
        simd: bool,
    ) -> Result<(), TooHot> {
        let relax = (-dt / self.tau_s).exp();
        let inv_capacity = 1.0 / self.heat_capacity;
        let (n, nl) = (chain.n, chain.n.saturating_sub(1));
        let t0 = self.t0_k;
        // Sliced up front, without a branch per ERE: the temperatures, then
        // the bins (a column's and the link to its left, once both its ends
        // are heated), the moves collected and refreshed after.
        let (temp, diss_col, diss_link) = (
            &mut chain.temp[..n],
            &chain.diss_col[..n],
            &chain.diss_link[..nl],
        );
        let t_max = self.t_max_k;
        let mut in_range = true;
        let mut heat = |t: &mut f64, d: f64, left: f64, right: f64| {
            let heat = d + 0.5 * (left + right);
            *t = t0 + (*t - t0) * relax + heat * inv_capacity;
            // Not finite fails too.
            in_range &= *t <= t_max;
        };
        // The chain's ends have one link; the EREs between, two, in a loop
        // without branches (the compiler vectorises it).
        if n > 0 {
            let right = if nl > 0 { diss_link[0] } else { 0.0 };
            heat(&mut temp[0], diss_col[0], 0.0, right);
        }
        if n > 1 {
            let (t, d) = (&mut temp[1..nl], &diss_col[1..nl]);
            let (lo, hi) = (&diss_link[..nl - 1], &diss_link[1..]);
            for i in 0..nl - 1 {
                heat(&mut t[i], d[i], lo[i], hi[i]);
            }
            heat(&mut temp[nl], diss_col[nl], diss_link[nl - 1], 0.0);
        }
        if !in_range {
            let first = temp.iter().find(|t| t.is_nan() || **t > t_max);
            return Err(TooHot(first.copied().unwrap_or(f64::NAN)));
        }
        let (bin_col, bin_link) = (&mut chain.bin_col[..n], &mut chain.bin_link[..nl]);
        let moved = &mut chain.ws.moved;
        moved.clear();
        let hot = rebin(simd, temp, bin_col, false, table, moved);
        rebin(simd, temp, bin_link, true, table, moved);
        chain.bin_hot = hot;
        // No row is made above the rubber's range: every temperature is in it.
        for k in 0..chain.ws.moved.len() {
            let (link, j) = chain.ws.moved[k];
            let j = j as usize;
            if link {
                table.ensure(chain.bin_link[j], model);
                chain.refresh_link(model, table, j);
            } else {
                table.ensure(chain.bin_col[j], model);
                chain.refresh_column(model, table, j);
            }
        }
        Ok(())
    }
}

/// The temperature bins (`ArmTable::bin_of`) of the columns (`link`
/// false: ERE j's temperature) or links (the mean of their two EREs'):
/// each bin that moved is stored and pushed to `moved` in order. Returns
/// the largest bin met. `simd`: in AVX registers ([`rebin_avx`]), only
/// where the CPU has AVX.
#[inline(always)]
fn rebin(
    simd: bool,
    temp: &[f64],
    bins: &mut [u32],
    link: bool,
    table: &ArmTable,
    moved: &mut Vec<(bool, u32)>,
) -> u32 {
    #[cfg(target_arch = "x86_64")]
    if simd {
        // SAFETY: `simd` only from `Thermal::apply_avx`, whose CPU has AVX.
        return unsafe { rebin_avx(temp, bins, link, table, moved) };
    }
    let _ = simd;
    rebin_from(temp, bins, link, table, moved, 0)
}

/// [`rebin`]'s portable code from `bins[from]` on.
fn rebin_from(
    temp: &[f64],
    bins: &mut [u32],
    link: bool,
    table: &ArmTable,
    moved: &mut Vec<(bool, u32)>,
    from: usize,
) -> u32 {
    let mut hot = 0;
    for (j, b) in bins.iter_mut().enumerate().skip(from) {
        let t = if link {
            0.5 * (temp[j] + temp[j + 1])
        } else {
            temp[j]
        };
        let bin = table.bin_of(t);
        if bin != *b {
            *b = bin;
            moved.push((link, j as u32));
        }
        hot = hot.max(bin);
    }
    hot
}

/// Pushes the bins of a group of four from `j` whose bits are set in
/// `bits` to `moved`, lowest first. Out of line and cold, so that the
/// group loop of [`rebin_avx`] keeps its running maximum in a register
/// (with the push inline, the compiler kept it in memory, a store and a
/// load on every group's chain).
#[cfg(target_arch = "x86_64")]
#[cold]
#[inline(never)]
fn push_moved(moved: &mut Vec<(bool, u32)>, link: bool, j: usize, mut bits: u32) {
    while bits != 0 {
        let l = bits.trailing_zeros() as usize;
        moved.push((link, (j + l) as u32));
        bits &= bits - 1;
    }
}

/// [`rebin`] four bins to a register, the same bins in the same order:
/// `ArmTable::bin_of`'s operations, its saturating cast as a clamp at 0 and a truncation
/// (bins stay far below 2^31: the temperatures are at most the material's
/// range), and only the bins of a group that moved looked at, one by one from
/// a mask of the four.
///
/// # Safety
/// The CPU must have AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn rebin_avx(
    temp: &[f64],
    bins: &mut [u32],
    link: bool,
    table: &ArmTable,
    moved: &mut Vec<(bool, u32)>,
) -> u32 {
    use std::arch::x86_64::*;
    let (t0, inv) = table.bin_scale();
    let m = bins.len();
    // The loads below read temp up to m (links: m + 1 <= temp.len()).
    assert!(temp.len() >= m + usize::from(link));
    let whole = m - m % 4;
    let (vt0, vinv, half, zero) = (
        _mm256_set1_pd(t0),
        _mm256_set1_pd(inv),
        _mm256_set1_pd(0.5),
        _mm256_setzero_pd(),
    );
    let mut vhot = _mm_setzero_si128();
    for j in (0..whole).step_by(4) {
        // SAFETY: AVX is present; j + 4 <= whole <= m, and for links
        // j + 5 <= m + 1 <= temp.len() (asserted); unaligned loads, and
        // the store of four bins at j..j + 4.
        unsafe {
            let ld = |k: usize| _mm256_loadu_pd(temp.as_ptr().add(k));
            let t = if link {
                _mm256_mul_pd(half, _mm256_add_pd(ld(j), ld(j + 1)))
            } else {
                ld(j)
            };
            let x = _mm256_add_pd(_mm256_mul_pd(_mm256_sub_pd(t, vt0), vinv), half);
            let b = _mm256_cvttpd_epi32(_mm256_max_pd(x, zero));
            vhot = _mm_max_epu32(vhot, b);
            let old = _mm_loadu_si128(bins.as_ptr().add(j).cast());
            // One bit per bin that moved, walked lowest first (the order
            // of the per-bin code), without a branch per bin.
            let same = _mm_movemask_ps(_mm_castsi128_ps(_mm_cmpeq_epi32(b, old))) as u32;
            let moved_bits = !same & 0xF;
            if moved_bits != 0 {
                _mm_storeu_si128(bins.as_mut_ptr().add(j).cast(), b);
                push_moved(moved, link, j, moved_bits);
            }
        }
    }
    let mut lanes = [0u32; 4];
    // SAFETY: AVX is present; a store of four u32 to a local array.
    unsafe { _mm_storeu_si128(lanes.as_mut_ptr().cast(), vhot) };
    let hot = lanes.into_iter().max().unwrap_or(0);
    hot.max(rebin_from(temp, bins, link, table, moved, whole))
}
