//! The arm passes of a step (MODEL.md 3): every column's and every link's
//! arms updated exactly, with their dissipation and next step's history
//! terms, fused in one pass over the arm state (the step's main memory
//! traffic). Columns and links are independent and may run on two threads.

use super::arm::{self, SlowSums, GROUP, HALF};
use super::model::ChainModel;
use super::table::ArmTable;

/// The four lanes of an AVX register as an array (a macro, not a closure:
/// a closure would not inherit the pass's target features).
#[cfg(target_arch = "x86_64")]
macro_rules! lanes_of {
    ($v:expr) => {{
        let mut a = [0.0f64; 4];
        std::arch::x86_64::_mm256_storeu_pd(a.as_mut_ptr(), $v);
        a
    }};
}

/// Whether the step's kernels run their AVX and FMA code: the arm passes,
/// the ramp's O(1) loop (`Chain::ramp_rescale`) and the tridiagonal
/// sweeps (the tests can ask for the portable code, to compare the two).
#[inline]
pub(super) fn simd() -> bool {
    #[cfg(test)]
    if PORTABLE.with(|p| p.get()) {
        return false;
    }
    arm::simd_available()
}

/// Whether the arm passes run their AVX-512 code too, eight blocks to a
/// register where the eight of a group lie in one or two rows (the tests
/// can ask for the AVX code alone, to compare the two).
#[inline]
pub(super) fn wide() -> bool {
    #[cfg(test)]
    if PORTABLE.with(|p| p.get()) || NARROW.with(|p| p.get()) {
        return false;
    }
    arm::wide_available()
}

#[cfg(test)]
thread_local! {
    /// Run the step's portable code on this thread (tests only).
    pub(super) static PORTABLE: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    /// Run the passes' AVX code without their AVX-512 code on this thread
    /// (tests only).
    pub(super) static NARROW: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    /// The groups of eight the passes' AVX-512 code ran on this thread, in
    /// one row and in two (tests only: that the code the tests compare ran).
    pub(super) static EIGHT: std::cell::Cell<[usize; 2]> = const { std::cell::Cell::new([0, 0]) };
}

/// The passes' partial sums added up, in a fixed order.
#[inline(always)]
fn sum_of_parts(p: [f64; HALF]) -> f64 {
    (p[0] + p[1]) + (p[2] + p[3])
}

/// The column half of the arm update: every column's arms, its dissipation,
/// history term and total force.
pub(super) struct ColumnPass<'a> {
    pub(super) model: &'a ChainModel,
    pub(super) table: &'a ArmTable,
    pub(super) rim: f64,
    pub(super) y_new: &'a [f64],
    pub(super) bins: &'a [u32],
    pub(super) scale: &'a [f64],
    /// Arms in state per column.
    pub(super) stride: usize,
    pub(super) u: &'a mut [f64],
    pub(super) range: Option<(&'a mut [f64], &'a mut [f64])>,
    /// The columns' arm forces, laid out by [`arm::slot`].
    pub(super) f: &'a mut [arm::ArmForce],
    pub(super) w: &'a mut [f64],
    pub(super) diss: &'a mut [f64],
    pub(super) stiffness: &'a [f64],
    pub(super) history: &'a mut [f64],
    /// Each column's total force after the update, N.
    pub(super) totals: &'a mut [f64],
    /// A pending ramp's ratios and softening weights per column.
    pub(super) ramp: Option<(&'a [f64], &'a [f64])>,
    /// 1 / c_i per arm in state (the ramp's energy weights).
    pub(super) inv_c: &'a [f64],
    /// The same, each eight times over (the AVX code's).
    pub(super) inv_c_wide: &'a [f64],
    /// Each column's slow-arm integral G, m s.
    pub(super) g: &'a mut [f64],
    /// The slow arms' sums, when the chain lumps any.
    pub(super) slow: Option<SlowSums>,
}

/// What the column pass sums over the columns (column j in partial sum
/// j % 4, the last n % 4 in a fifth, then added in a fixed order).
pub(super) struct ColumnSums {
    /// Dissipation, J.
    pub(super) dissipation: f64,
    /// The rim reaction, N.
    pub(super) rim_force: f64,
    /// The arm springs' softening work of a pending ramp, J.
    pub(super) softening: f64,
}

/// The column pass's kernel for its pass's options (a ramp pending, the
/// range tracked, slow arms lumped): each a constant of its own copy, so
/// the loop tests none of them per group.
macro_rules! column_variant {
    ($pass:expr, $simd:literal) => {{
        let p = $pass;
        match (p.ramp.is_some(), p.range.is_some(), p.slow.is_some()) {
            (false, false, false) => p.run_with::<$simd, false, false, false>(),
            (false, false, true) => p.run_with::<$simd, false, false, true>(),
            (false, true, false) => p.run_with::<$simd, false, true, false>(),
            (false, true, true) => p.run_with::<$simd, false, true, true>(),
            (true, false, false) => p.run_with::<$simd, true, false, false>(),
            (true, false, true) => p.run_with::<$simd, true, false, true>(),
            (true, true, false) => p.run_with::<$simd, true, true, false>(),
            (true, true, true) => p.run_with::<$simd, true, true, true>(),
        }
    }};
}

impl ColumnPass<'_> {
    pub(super) fn run(self) -> ColumnSums {
        #[cfg(target_arch = "x86_64")]
        if wide() {
            // SAFETY: AVX-512F, AVX2 and FMA are present.
            return unsafe { self.run_avx512() };
        }
        #[cfg(target_arch = "x86_64")]
        if simd() {
            // SAFETY: AVX and FMA are present.
            return unsafe { self.run_avx() };
        }
        // SAFETY: the portable kernel has no requirement.
        unsafe { column_variant!(self, 0) }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx,fma")]
    unsafe fn run_avx(self) -> ColumnSums {
        // SAFETY: this function's features are the kernel's requirement.
        unsafe { column_variant!(self, 1) }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2,fma")]
    unsafe fn run_avx512(self) -> ColumnSums {
        // SAFETY: this function's features are the kernel's requirement.
        unsafe { column_variant!(self, 2) }
    }

    /// The kernel of [`column_variant`]'s copy: `SIMD` 0 is the portable
    /// code, 1 the AVX code, 2 the AVX code with whole groups of one or two
    /// rows in AVX-512; `RANGE` and `SLOW` say whether `range` and `slow` are set
    /// (a range set otherwise panics).
    ///
    /// # Safety
    /// With `SIMD` 1 the CPU must have AVX and FMA, with 2 AVX-512F, AVX2
    /// and FMA.
    #[inline(always)]
    unsafe fn run_with<const SIMD: u8, const RAMP: bool, const RANGE: bool, const SLOW: bool>(
        mut self,
    ) -> ColumnSums {
        let l0 = self.model.l0_m;
        let stride = self.stride;
        let n = self.u.len();
        let f = &mut *self.f;
        // Every per-column array sliced to n up front (no index check per
        // column and array), and the arm row looked up again only when the
        // bin changes from the last column's: this loop's fixed cost per
        // column is of the order of its arm kernel's.
        let (y_new, bins) = (&self.y_new[..n], &self.bins[..n]);
        let scale = &self.scale[..n];
        let (u, w) = (&mut self.u[..n], &mut self.w[..n]);
        let (diss_out, totals) = (&mut self.diss[..n], &mut self.totals[..n]);
        let (stiffness, history) = (&self.stiffness[..n], &mut self.history[..n]);
        // The slow sums and the range as values: the loop reads them only
        // in the copies whose constant says they are set.
        debug_assert_eq!(SLOW, self.slow.is_some(), "the copy for the options");
        let (g, sl) = (&mut self.g[..n], self.slow.unwrap_or_default());
        let (ratios, weights) = self.ramp.unwrap_or((&[], &[]));
        let (ratios, weights) = if RAMP {
            (&ratios[..n], &weights[..n])
        } else {
            (ratios, weights)
        };
        debug_assert_eq!(RANGE, self.range.is_some(), "the copy for the options");
        let (lo, hi) = match self.range.take() {
            Some((lo, hi)) if RANGE => (&mut lo[..n], &mut hi[..n]),
            _ => (&mut [][..], &mut [][..]),
        };
        // The AVX loop's stores to the range are unchecked.
        assert!(
            !RANGE || (lo.len() == n && hi.len() == n),
            "the range is set"
        );
        let rim = self.rim;
        // The totals in four partial sums, column j in sum j % 4, and the
        // last n % 4 columns in a fifth: the AVX code's lanes, which then
        // need no sums across them per group.
        let whole = n - n % HALF;
        let (mut diss, mut force) = ([0.0f64; HALF], [0.0f64; HALF]);
        let (mut diss_tail, mut force_tail, mut soft) = (0.0, 0.0, 0.0);
        let mut bin = bins.first().copied().unwrap_or(0);
        let mut row = self.table.row(bin);
        debug_assert_eq!(
            row.column.arms(),
            self.stride,
            "the chain is laid out for its table"
        );
        let mut start = 0;
        #[cfg(target_arch = "x86_64")]
        if SIMD > 0 {
            use std::arch::x86_64::*;
            // A group of four columns at a time, one column per lane: its
            // arms (arm i of the four in one register) and the rest of the
            // update, each lane the operations of the per-column code below
            // in its order, its partial sums too (bitwise its numbers).
            // SAFETY: AVX and FMA are present (the caller's contract; with
            // SIMD 2 AVX-512F and AVX2 too); every load and store is of four
            // values inside the sliced arrays (j + 4 <= n), or of eight in
            // the eight-lane step (j + 8 <= n), unaligned.
            // four_blocks and eight_blocks take each group's forces without
            // a check.
            assert!(
                f.len() >= arm::state_len(whole, stride),
                "the arm state holds every group"
            );
            unsafe {
                let (vrim, vl0) = (_mm256_set1_pd(rim), _mm256_set1_pd(l0));
                let (mut vdiss, mut vforce) = (_mm256_setzero_pd(), _mm256_setzero_pd());
                while start + 4 <= n {
                    let j = start;
                    // A whole group in one or two bins: its eight columns in
                    // the eight lanes of AVX-512 registers, the operations of
                    // the four-lane code below, and its partial sums' order
                    // (the group's first four columns, then the others).
                    let two = if SIMD == 2 && j % GROUP == 0 && j + GROUP <= n {
                        two_bins(bins, j)
                    } else {
                        None
                    };
                    if let Some((b0, b1, second)) = two {
                        let rows = eight_rows(self.table, (&mut bin, &mut row), b0, b1);
                        #[cfg(test)]
                        count_eight(second);
                        let ld = |a: &[f64]| a.as_ptr().add(j);
                        let u_new = _mm512_add_pd(
                            _mm512_sub_pd(_mm512_loadu_pd(ld(y_new)), _mm512_set1_pd(rim)),
                            _mm512_set1_pd(l0),
                        );
                        let u_old = _mm512_loadu_pd(ld(u));
                        let du = _mm512_sub_pd(u_new, u_old);
                        let s = _mm512_loadu_pd(ld(scale));
                        let inv_s = _mm512_div_pd(_mm512_set1_pd(1.0), s);
                        let sds = _mm512_mul_pd(s, du);
                        let (d, h, [memory, hh], k) = eight_blocks::<RAMP, false>(
                            Four {
                                table: self.table,
                                bins,
                                f,
                                stride,
                                w,
                                ramp: (ratios, weights),
                                inv_c_wide: self.inv_c_wide,
                            },
                            (rows, second),
                            j,
                            [du, sds, inv_s, inv_s, sds],
                            &mut soft,
                        );
                        let mut hist_new =
                            _mm512_sub_pd(h, _mm512_mul_pd(_mm512_mul_pd(s, memory), u_new));
                        let mut d = d;
                        if SLOW {
                            let pg = g.as_mut_ptr().add(j);
                            sl.step_avx512((s, hh), k, (u_old, u_new), pg, (&mut d, &mut hist_new));
                        }
                        _mm512_storeu_pd(diss_out.as_mut_ptr().add(j), d);
                        vdiss = add_halves(vdiss, d);
                        _mm512_storeu_pd(u.as_mut_ptr().add(j), u_new);
                        if RANGE {
                            let (pl, ph) = (lo.as_mut_ptr().add(j), hi.as_mut_ptr().add(j));
                            _mm512_storeu_pd(pl, _mm512_min_pd(u_new, _mm512_loadu_pd(pl)));
                            _mm512_storeu_pd(ph, _mm512_max_pd(u_new, _mm512_loadu_pd(ph)));
                        }
                        let hist = history.as_mut_ptr().add(j);
                        let total = _mm512_add_pd(
                            _mm512_mul_pd(_mm512_loadu_pd(ld(stiffness)), u_new),
                            _mm512_loadu_pd(hist),
                        );
                        _mm512_storeu_pd(totals.as_mut_ptr().add(j), total);
                        vforce = add_halves(vforce, total);
                        _mm512_storeu_pd(hist, hist_new);
                        start += GROUP;
                        continue;
                    }
                    let u_new = _mm256_add_pd(
                        _mm256_sub_pd(_mm256_loadu_pd(y_new.as_ptr().add(j)), vrim),
                        vl0,
                    );
                    let du = _mm256_sub_pd(u_new, _mm256_loadu_pd(u.as_ptr().add(j)));
                    let s = _mm256_loadu_pd(scale.as_ptr().add(j));
                    let inv_s = _mm256_div_pd(_mm256_set1_pd(1.0), s);
                    let sds = _mm256_mul_pd(s, du);
                    let (d, h, [memory, hh], k) = four_blocks::<RAMP, false>(
                        Four {
                            table: self.table,
                            bins,
                            f,
                            stride,
                            w,
                            ramp: (ratios, weights),
                            inv_c_wide: self.inv_c_wide,
                        },
                        (&mut bin, &mut row),
                        j,
                        [du, sds, inv_s, inv_s, sds],
                        &mut soft,
                    );
                    let mut hist_new =
                        _mm256_sub_pd(h, _mm256_mul_pd(_mm256_mul_pd(s, memory), u_new));
                    let mut d = d;
                    if SLOW {
                        let (u0, pg) = (_mm256_loadu_pd(u.as_ptr().add(j)), g.as_mut_ptr().add(j));
                        sl.step_avx((s, hh), k, (u0, u_new), pg, (&mut d, &mut hist_new));
                    }
                    _mm256_storeu_pd(diss_out.as_mut_ptr().add(j), d);
                    vdiss = _mm256_add_pd(vdiss, d);
                    _mm256_storeu_pd(u.as_mut_ptr().add(j), u_new);
                    if RANGE {
                        let (pl, ph) = (lo.as_mut_ptr().add(j), hi.as_mut_ptr().add(j));
                        _mm256_storeu_pd(pl, _mm256_min_pd(u_new, _mm256_loadu_pd(pl)));
                        _mm256_storeu_pd(ph, _mm256_max_pd(u_new, _mm256_loadu_pd(ph)));
                    }
                    let hist = history.as_mut_ptr().add(j);
                    let total = _mm256_add_pd(
                        _mm256_mul_pd(_mm256_loadu_pd(stiffness.as_ptr().add(j)), u_new),
                        _mm256_loadu_pd(hist),
                    );
                    _mm256_storeu_pd(totals.as_mut_ptr().add(j), total);
                    vforce = _mm256_add_pd(vforce, total);
                    _mm256_storeu_pd(hist, hist_new);
                    start += 4;
                }
                (diss, force) = (lanes_of!(vdiss), lanes_of!(vforce));
            }
        }
        for j in start..n {
            if bins[j] != bin {
                bin = bins[j];
                row = self.table.row(bin);
            }
            let u_new = y_new[j] - rim + l0;
            let du = u_new - u[j];
            let s = scale[j];
            let inv_s = 1.0 / s;
            let r = if RAMP { ratios[j] } else { 1.0 };
            let (d, h, e) = row.column.block::<RAMP>(
                &mut f[arm::block_at(stride, j)..],
                arm::GROUP,
                du,
                s,
                inv_s,
                r,
                self.inv_c,
            );
            if RAMP {
                soft += weights[j] * e;
            }
            // The fast arms: old forces c_i tau_i W, new ones c_i tau_i W'.
            let (lump, w_old) = (&row.column_fast, w[j]);
            let mut d = d + (du * w_old * lump.q_db + inv_s * w_old * w_old * lump.q_dc);
            w[j] = row.fast_rate * (s * du);
            let mut hist = h - s * row.column_memory * u_new;
            if SLOW {
                let (s_hh, u_old) = ((s, row.slow_half_h), u[j]);
                let k = &row.column_slow;
                sl.step(s_hh, k, (u_old, u_new), &mut g[j], (&mut d, &mut hist));
            }
            diss_out[j] = d;
            if j < whole {
                diss[j % HALF] += d;
            } else {
                diss_tail += d;
            }
            u[j] = u_new;
            if RANGE {
                lo[j] = lo[j].min(u_new);
                hi[j] = hi[j].max(u_new);
            }
            // The new forces sum to kc u' + hc with this step's kc and hc.
            let total = stiffness[j] * u_new + history[j];
            totals[j] = total;
            if j < whole {
                force[j % HALF] += total;
            } else {
                force_tail += total;
            }
            history[j] = hist;
        }
        ColumnSums {
            dissipation: sum_of_parts(diss) + diss_tail,
            rim_force: sum_of_parts(force) + force_tail,
            softening: soft,
        }
    }
}

/// The link half of the arm update.
pub(super) struct LinkPass<'a> {
    pub(super) model: &'a ChainModel,
    pub(super) table: &'a ArmTable,
    pub(super) y: &'a [f64],
    pub(super) y_new: &'a [f64],
    pub(super) bins: &'a [u32],
    pub(super) scale: &'a [f64],
    /// Arms in state per link.
    pub(super) stride: usize,
    /// The links' arm forces, laid out by [`arm::slot`].
    pub(super) f: &'a mut [arm::ArmForce],
    pub(super) w: &'a mut [f64],
    pub(super) diss: &'a mut [f64],
    pub(super) history: &'a mut [f64],
    /// A pending ramp's ratios and softening weights per link.
    pub(super) ramp: Option<(&'a [f64], &'a [f64])>,
    /// 1 / c_i per arm in state of the column springs (the ramp's energy weights).
    pub(super) inv_c: &'a [f64],
    /// The same, each eight times over (the AVX code's).
    pub(super) inv_c_wide: &'a [f64],
    /// Each link's slow-arm integral G, m s.
    pub(super) g: &'a mut [f64],
    /// The slow arms' sums of the link springs, when the chain lumps any.
    pub(super) slow: Option<SlowSums>,
}

/// The link pass's kernel for its pass's options (a ramp pending, slow
/// arms lumped), as [`column_variant`] makes the column pass's.
macro_rules! link_variant {
    ($pass:expr, $simd:literal) => {{
        let p = $pass;
        match (p.ramp.is_some(), p.slow.is_some()) {
            (false, false) => p.run_with::<$simd, false, false>(),
            (false, true) => p.run_with::<$simd, false, true>(),
            (true, false) => p.run_with::<$simd, true, false>(),
            (true, true) => p.run_with::<$simd, true, true>(),
        }
    }};
}

impl LinkPass<'_> {
    /// Returns (dissipation, the arm springs' softening work of a pending
    /// ramp), J, summed over the links as the column pass sums.
    pub(super) fn run(self) -> (f64, f64) {
        if !self.model.has_links() {
            return (0.0, 0.0);
        }
        #[cfg(target_arch = "x86_64")]
        if wide() {
            // SAFETY: AVX-512F, AVX2 and FMA are present.
            return unsafe { self.run_avx512() };
        }
        #[cfg(target_arch = "x86_64")]
        if simd() {
            // SAFETY: AVX and FMA are present.
            return unsafe { self.run_avx() };
        }
        // SAFETY: the portable kernel has no requirement.
        unsafe { link_variant!(self, 0) }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx,fma")]
    unsafe fn run_avx(self) -> (f64, f64) {
        // SAFETY: this function's features are the kernel's requirement.
        unsafe { link_variant!(self, 1) }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2,fma")]
    unsafe fn run_avx512(self) -> (f64, f64) {
        // SAFETY: this function's features are the kernel's requirement.
        unsafe { link_variant!(self, 2) }
    }

    /// The kernel of [`link_variant`]'s copy: `SIMD` as the column pass's,
    /// `SLOW` says whether `slow` is set.
    ///
    /// # Safety
    /// As the column pass's kernel.
    #[inline(always)]
    unsafe fn run_with<const SIMD: u8, const RAMP: bool, const SLOW: bool>(self) -> (f64, f64) {
        let stride = self.stride;
        let (ratio, inv_ratio) = (self.model.link_ratio, 1.0 / self.model.link_ratio);
        let f = &mut *self.f;
        let nl = self.history.len();
        // Sliced up front and the row cached by bin, as in the column pass.
        let (y, y_new) = (&self.y[..nl + 1], &self.y_new[..nl + 1]);
        let (bins, scale) = (&self.bins[..nl], &self.scale[..nl]);
        let (w, diss_out, history) = (
            &mut self.w[..nl],
            &mut self.diss[..nl],
            &mut self.history[..nl],
        );
        // The slow sums as a value, read only where `SLOW` says they are set.
        debug_assert_eq!(SLOW, self.slow.is_some(), "the copy for the options");
        let (g, sl) = (&mut self.g[..nl], self.slow.unwrap_or_default());
        let (ratios, weights) = self.ramp.unwrap_or((&[], &[]));
        let (ratios, weights) = if RAMP {
            (&ratios[..nl], &weights[..nl])
        } else {
            (ratios, weights)
        };
        // Partial sums as in the column pass.
        let whole = nl - nl % HALF;
        let (mut diss, mut diss_tail, mut soft) = ([0.0f64; HALF], 0.0, 0.0);
        let mut bin = bins.first().copied().unwrap_or(0);
        let mut row = self.table.row(bin);
        debug_assert_eq!(
            row.column.arms(),
            self.stride,
            "the chain is laid out for its table"
        );
        let mut start = 0;
        #[cfg(target_arch = "x86_64")]
        if SIMD > 0 {
            use std::arch::x86_64::*;
            // Four links at a time, as the column pass does (and eight).
            // SAFETY: AVX and FMA are present (the caller's contract; with
            // SIMD 2 AVX-512F and AVX2 too); every load and store is of four
            // values inside the sliced arrays (j + 4 <= nl, and y, y_new
            // have nl + 1), or of eight (j + 8 <= nl, y and y_new read up
            // to j + 9 <= nl + 1), unaligned.
            // four_blocks and eight_blocks take each group's forces without
            // a check.
            assert!(
                f.len() >= arm::state_len(whole, stride),
                "the arm state holds every group"
            );
            unsafe {
                let (vratio, vinv_ratio) = (_mm256_set1_pd(ratio), _mm256_set1_pd(inv_ratio));
                let mut vdiss = _mm256_setzero_pd();
                while start + 4 <= nl {
                    let j = start;
                    let at = |a: &[f64], k: usize| a.as_ptr().add(k);
                    let two = if SIMD == 2 && j % GROUP == 0 && j + GROUP <= nl {
                        two_bins(bins, j)
                    } else {
                        None
                    };
                    if let Some((b0, b1, second)) = two {
                        let rows = eight_rows(self.table, (&mut bin, &mut row), b0, b1);
                        #[cfg(test)]
                        count_eight(second);
                        // (A macro, not a closure: a closure would not
                        // inherit the pass's target features.)
                        macro_rules! ld {
                            ($a:expr, $k:expr) => {
                                _mm512_loadu_pd(at($a, $k))
                            };
                        }
                        let d_old = _mm512_sub_pd(ld!(y, j + 1), ld!(y, j));
                        let d_new = _mm512_sub_pd(ld!(y_new, j + 1), ld!(y_new, j));
                        let s = ld!(scale, j);
                        let inv_s = _mm512_div_pd(_mm512_set1_pd(1.0), s);
                        let dd = _mm512_sub_pd(d_new, d_old);
                        let sds = _mm512_mul_pd(_mm512_mul_pd(s, _mm512_set1_pd(ratio)), dd);
                        let inv_k = _mm512_mul_pd(inv_s, _mm512_set1_pd(inv_ratio));
                        let (d, h, [memory, hh], k) = eight_blocks::<RAMP, true>(
                            Four {
                                table: self.table,
                                bins,
                                f,
                                stride,
                                w,
                                ramp: (ratios, weights),
                                inv_c_wide: self.inv_c_wide,
                            },
                            (rows, second),
                            j,
                            [dd, sds, inv_k, inv_s, _mm512_mul_pd(s, dd)],
                            &mut soft,
                        );
                        let mut hist_new =
                            _mm512_sub_pd(h, _mm512_mul_pd(_mm512_mul_pd(s, memory), d_new));
                        let mut d = d;
                        if SLOW {
                            let pg = g.as_mut_ptr().add(j);
                            sl.step_avx512((s, hh), k, (d_old, d_new), pg, (&mut d, &mut hist_new));
                        }
                        _mm512_storeu_pd(diss_out.as_mut_ptr().add(j), d);
                        vdiss = add_halves(vdiss, d);
                        _mm512_storeu_pd(history.as_mut_ptr().add(j), hist_new);
                        start += GROUP;
                        continue;
                    }
                    let d_old =
                        _mm256_sub_pd(_mm256_loadu_pd(at(y, j + 1)), _mm256_loadu_pd(at(y, j)));
                    let d_new = _mm256_sub_pd(
                        _mm256_loadu_pd(at(y_new, j + 1)),
                        _mm256_loadu_pd(at(y_new, j)),
                    );
                    let s = _mm256_loadu_pd(at(scale, j));
                    let inv_s = _mm256_div_pd(_mm256_set1_pd(1.0), s);
                    let dd = _mm256_sub_pd(d_new, d_old);
                    // The kernel's scale is s ratio, its inverse inv_s / ratio.
                    let sds = _mm256_mul_pd(_mm256_mul_pd(s, vratio), dd);
                    let inv_k = _mm256_mul_pd(inv_s, vinv_ratio);
                    let (d, h, [memory, hh], k) = four_blocks::<RAMP, true>(
                        Four {
                            table: self.table,
                            bins,
                            f,
                            stride,
                            w,
                            ramp: (ratios, weights),
                            inv_c_wide: self.inv_c_wide,
                        },
                        (&mut bin, &mut row),
                        j,
                        [dd, sds, inv_k, inv_s, _mm256_mul_pd(s, dd)],
                        &mut soft,
                    );
                    let mut hist_new =
                        _mm256_sub_pd(h, _mm256_mul_pd(_mm256_mul_pd(s, memory), d_new));
                    let mut d = d;
                    if SLOW {
                        let pg = g.as_mut_ptr().add(j);
                        sl.step_avx((s, hh), k, (d_old, d_new), pg, (&mut d, &mut hist_new));
                    }
                    _mm256_storeu_pd(diss_out.as_mut_ptr().add(j), d);
                    vdiss = _mm256_add_pd(vdiss, d);
                    _mm256_storeu_pd(history.as_mut_ptr().add(j), hist_new);
                    start += 4;
                }
                diss = lanes_of!(vdiss);
            }
        }
        for j in start..nl {
            if bins[j] != bin {
                bin = bins[j];
                row = self.table.row(bin);
            }
            let d_old = y[j + 1] - y[j];
            let d_new = y_new[j + 1] - y_new[j];
            let s = scale[j];
            let (dd, inv_s) = (d_new - d_old, 1.0 / s);
            // The column coefficients with the link springs' ratio folded
            // into the scale: c_ki g s = c_i g (ratio s).
            let r = if RAMP { ratios[j] } else { 1.0 };
            let (d, h, e) = row.column.block::<RAMP>(
                &mut f[arm::block_at(stride, j)..],
                arm::GROUP,
                dd,
                s * ratio,
                inv_s * inv_ratio,
                r,
                self.inv_c,
            );
            if RAMP {
                soft += weights[j] * e;
            }
            let (lump, w_old) = (&row.link_fast, w[j]);
            let mut d = d + (dd * w_old * lump.q_db + inv_s * w_old * w_old * lump.q_dc);
            w[j] = row.fast_rate * (s * dd);
            let mut hist = h - s * row.link_memory * d_new;
            if SLOW {
                let (s_hh, k) = ((s, row.slow_half_h), &row.link_slow);
                sl.step(s_hh, k, (d_old, d_new), &mut g[j], (&mut d, &mut hist));
            }
            diss_out[j] = d;
            if j < whole {
                diss[j % HALF] += d;
            } else {
                diss_tail += d;
            }
            history[j] = hist;
        }
        (sum_of_parts(diss) + diss_tail, soft)
    }
}

/// What [`four_blocks`] and [`eight_blocks`] read and write besides the
/// blocks' lanes.
#[cfg(target_arch = "x86_64")]
struct Four<'a, 't> {
    table: &'t ArmTable,
    bins: &'a [u32],
    f: &'a mut [arm::ArmForce],
    stride: usize,
    w: &'a mut [f64],
    /// A pending ramp's ratios and softening weights (`RAMP` only).
    ramp: (&'a [f64], &'a [f64]),
    /// 1 / c_i per arm in state, each eight times over.
    inv_c_wide: &'a [f64],
}

/// The group of blocks j..j + 4 (j a multiple of four) of the column pass
/// (`LINK` false) or the link pass, in four lanes: the four blocks' arms
/// ([`arm::group_avx`], their coefficients read four times over where the
/// four share a row, as they mostly do, transposed where they do not), then the
/// lumped fast arms, each lane the per-block code's operations in its
/// order. `x` is [ds, the kernel's s ds, its 1/s, the block's 1/s, the
/// block's s ds] per lane (a link's kernel runs at its scale times
/// `link_ratio`). The row cache `(bin, row)` is the pass's. Returns
/// (dissipation J, history sum a f' N, [the rows' history coefficients of
/// the new stretch N/m, their half reduced steps s], their slow arms'
/// [`SlowStep`](super::arm::SlowStep) coefficients) per lane; adds the
/// ramp's softening to `soft` block by block, and stores the new fast
/// factors.
///
/// # Safety
/// The CPU must have AVX and FMA, and blocks j..j + 4 must be in the
/// arrays (their forces in `f`, which is not checked here).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn four_blocks<'t, const RAMP: bool, const LINK: bool>(
    b: Four<'_, 't>,
    (bin, row): (&mut u32, &mut &'t super::arm::ArmRow),
    j: usize,
    x: [std::arch::x86_64::__m256d; 5],
    soft: &mut f64,
) -> (
    std::arch::x86_64::__m256d,
    std::arch::x86_64::__m256d,
    [std::arch::x86_64::__m256d; 2],
    [std::arch::x86_64::__m256d; 6],
) {
    use std::arch::x86_64::*;
    let [ds, sds, inv_k, inv_s, s_ds] = x;
    // SAFETY: passed on from the caller.
    unsafe {
        let mut rows = [*row; 4];
        // Most groups lie in the last group's bin: one compare of the four
        // in a register (the four u32 are in `bins`: j + 4 <= its length).
        let in_bin = _mm_movemask_epi8(_mm_cmpeq_epi32(
            _mm_loadu_si128(b.bins.as_ptr().add(j) as *const __m128i),
            _mm_set1_epi32(*bin as i32),
        )) == 0xFFFF;
        let same = if in_bin {
            true
        } else {
            let four = &b.bins[j..j + 4];
            for c in 0..4 {
                if four[c] != *bin {
                    *bin = four[c];
                    *row = b.table.row(*bin);
                }
                rows[c] = *row;
            }
            std::ptr::eq(rows[0], rows[1])
                && std::ptr::eq(rows[0], rows[2])
                && std::ptr::eq(rows[0], rows[3])
        };
        let r = if RAMP {
            _mm256_loadu_pd(b.ramp.0.as_ptr().add(j))
        } else {
            _mm256_set1_pd(1.0)
        };
        // The caller checked that every group's forces are in `f`.
        let group = std::slice::from_raw_parts_mut(
            b.f.as_mut_ptr().add(arm::block_at(b.stride, j)),
            arm::half_len(b.stride),
        );
        let passes = rows.map(|r| &r.column);
        let [kd, kh, ke] = if same {
            arm::group_avx::<RAMP, true>(passes, group, ds, sds, inv_k, r, b.inv_c_wide)
        } else {
            arm::group_avx::<RAMP, false>(passes, group, ds, sds, inv_k, r, b.inv_c_wide)
        };
        // Each row's scalars in its lane, built in registers (scalar stores
        // read back as one vector would wait for the stores to retire); one
        // broadcast where the four blocks share their row.
        macro_rules! per_lane {
            ($($field:tt)+) => {
                if same {
                    _mm256_set1_pd(rows[0].$($field)+)
                } else {
                    _mm256_set_pd(
                        rows[3].$($field)+,
                        rows[2].$($field)+,
                        rows[1].$($field)+,
                        rows[0].$($field)+,
                    )
                }
            };
        }
        let ca = per_lane!(column.ca_sum);
        let (q_db, q_dc) = if LINK {
            (per_lane!(link_fast.q_db), per_lane!(link_fast.q_dc))
        } else {
            (per_lane!(column_fast.q_db), per_lane!(column_fast.q_dc))
        };
        let memory = if LINK {
            per_lane!(link_memory)
        } else {
            per_lane!(column_memory)
        };
        let (rate, half_h) = (per_lane!(fast_rate), per_lane!(slow_half_h));
        // The slow arms' step coefficients (the caller uses them only where
        // the chain lumps slow arms).
        macro_rules! slow_lanes {
            ($step:ident) => {
                [
                    per_lane!($step.k[0]),
                    per_lane!($step.k[1]),
                    per_lane!($step.k[2]),
                    per_lane!($step.k[3]),
                    per_lane!($step.k[4]),
                    per_lane!($step.k[5]),
                ]
            };
        }
        let slow = if LINK {
            slow_lanes!(link_slow)
        } else {
            slow_lanes!(column_slow)
        };
        // The kernel's s ds^2 sum c da + the arms' sums.
        let d = _mm256_add_pd(_mm256_mul_pd(_mm256_mul_pd(sds, ds), ca), kd);
        let h = kh;
        if RAMP {
            // The four products in one multiply (each rounds as the
            // per-block one), added to the sum block by block in order.
            // The weights hold blocks j..j + 4 (the caller's contract).
            let we = _mm256_mul_pd(_mm256_loadu_pd(b.ramp.1.as_ptr().add(j)), ke);
            let (lo, hi) = (_mm256_castpd256_pd128(we), _mm256_extractf128_pd::<1>(we));
            let mut acc = _mm_set_sd(*soft);
            acc = _mm_add_sd(acc, lo);
            acc = _mm_add_sd(acc, _mm_unpackhi_pd(lo, lo));
            acc = _mm_add_sd(acc, hi);
            acc = _mm_add_sd(acc, _mm_unpackhi_pd(hi, hi));
            *soft = _mm_cvtsd_f64(acc);
        }
        // The fast arms: old forces c_i tau_i W, new ones c_i tau_i W'.
        let pw = b.w.as_mut_ptr().add(j);
        let w_old = _mm256_loadu_pd(pw);
        let fast_d = _mm256_add_pd(
            _mm256_mul_pd(_mm256_mul_pd(ds, w_old), q_db),
            _mm256_mul_pd(_mm256_mul_pd(_mm256_mul_pd(inv_s, w_old), w_old), q_dc),
        );
        let w_new = _mm256_mul_pd(rate, s_ds);
        _mm256_storeu_pd(pw, w_new);
        (_mm256_add_pd(d, fast_d), h, [memory, half_h], slow)
    }
}

/// The temperature bins of blocks j..j + 8 when there are at most two:
/// the first block's, the other one (the first's again if none) and the
/// lanes in it (bit l for block j + l), from two compares of the eight in
/// a register; `None` for three or more (the four-lane code takes them).
///
/// # Safety
/// The CPU must have AVX2, and `bins` must hold j + 8 values.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn two_bins(bins: &[u32], j: usize) -> Option<(u32, u32, u8)> {
    use std::arch::x86_64::*;
    debug_assert!(j + GROUP <= bins.len());
    // SAFETY: passed on from the caller.
    unsafe {
        let eight = _mm256_loadu_si256(bins.as_ptr().add(j) as *const __m256i);
        // (A macro, not a closure: a closure would not inherit the
        // caller's target features.)
        macro_rules! lanes {
            ($b:expr) => {{
                let eq = _mm256_cmpeq_epi32(eight, _mm256_set1_epi32($b as i32));
                _mm256_movemask_ps(_mm256_castsi256_ps(eq)) as u8
            }};
        }
        let b0 = *bins.get_unchecked(j);
        let first = lanes!(b0);
        if first == 0xFF {
            return Some((b0, b0, 0));
        }
        let b1 = *bins.get_unchecked(j + (!first).trailing_zeros() as usize);
        let second = lanes!(b1);
        (first | second == 0xFF).then_some((b0, b1, second))
    }
}

/// The rows of bins `b0` and `b1` (the pass's row cache `(bin, row)`
/// serving the first, then left at the second: the next group's most
/// likely bin).
#[inline(always)]
fn eight_rows<'t>(
    table: &'t ArmTable,
    (bin, row): (&mut u32, &mut &'t super::arm::ArmRow),
    b0: u32,
    b1: u32,
) -> [&'t super::arm::ArmRow; 2] {
    if b0 != *bin {
        *bin = b0;
        *row = table.row(b0);
    }
    let first = *row;
    if b1 != b0 {
        *bin = b1;
        *row = table.row(b1);
    }
    [first, *row]
}

/// Counts a group of eight the AVX-512 code ran, in one row (`second`
/// 0) or in two, in [`EIGHT`] (tests only).
#[cfg(test)]
fn count_eight(second: u8) {
    EIGHT.with(|e| {
        let mut c = e.get();
        c[usize::from(second != 0)] += 1;
        e.set(c);
    });
}

/// `acc` plus the first four lanes of `x`, then plus its last four: the
/// four-lane partial sums of a whole group in the order the four-lane code
/// adds its two halves.
///
/// # Safety
/// The CPU must have AVX-512F.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn add_halves(
    acc: std::arch::x86_64::__m256d,
    x: std::arch::x86_64::__m512d,
) -> std::arch::x86_64::__m256d {
    use std::arch::x86_64::*;
    // SAFETY: passed on from the caller.
    unsafe {
        let lo = _mm512_castpd512_pd256(x);
        let hi = _mm512_extractf64x4_pd::<1>(x);
        _mm256_add_pd(_mm256_add_pd(acc, lo), hi)
    }
}

/// [`four_blocks`] for the eight blocks j..j + 8 of one whole group (j a
/// multiple of eight) in the eight lanes of AVX-512 registers
/// ([`arm::group_avx512`]), their rows `rows[0]` and `rows[1]` in the
/// lanes whose bit of `second` is set, each lane the per-block code's
/// operations in its order: the same arguments and results, eight lanes
/// wide (the row cache is the caller's; the ramp's eight products are
/// added to `soft` block by block).
///
/// # Safety
/// The CPU must have AVX-512F, and blocks j..j + 8 must be in the arrays
/// (their forces in `f`, which is not checked here).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn eight_blocks<const RAMP: bool, const LINK: bool>(
    b: Four<'_, '_>,
    (rows, second): ([&super::arm::ArmRow; 2], u8),
    j: usize,
    x: [std::arch::x86_64::__m512d; 5],
    soft: &mut f64,
) -> (
    std::arch::x86_64::__m512d,
    std::arch::x86_64::__m512d,
    [std::arch::x86_64::__m512d; 2],
    [std::arch::x86_64::__m512d; 6],
) {
    use std::arch::x86_64::*;
    let [ds, sds, inv_k, inv_s, s_ds] = x;
    // SAFETY: passed on from the caller.
    unsafe {
        let r = if RAMP {
            _mm512_loadu_pd(b.ramp.0.as_ptr().add(j))
        } else {
            _mm512_set1_pd(1.0)
        };
        // The caller checked that every group's forces are in `f`.
        let group = std::slice::from_raw_parts_mut(
            b.f.as_mut_ptr().add(arm::block_at(b.stride, j)),
            GROUP * b.stride,
        );
        let passes = [&rows[0].column, &rows[1].column];
        let [kd, kh, ke] = if second == 0 {
            arm::group_avx512::<RAMP, false>(passes, 0, group, ds, sds, inv_k, r, b.inv_c_wide)
        } else {
            arm::group_avx512::<RAMP, true>(passes, second, group, ds, sds, inv_k, r, b.inv_c_wide)
        };
        // Each row's scalars in its lanes: one broadcast, or two blended.
        macro_rules! per_lane {
            ($($field:tt)+) => {
                if second == 0 {
                    _mm512_set1_pd(rows[0].$($field)+)
                } else {
                    _mm512_mask_blend_pd(
                        second,
                        _mm512_set1_pd(rows[0].$($field)+),
                        _mm512_set1_pd(rows[1].$($field)+),
                    )
                }
            };
        }
        let ca = per_lane!(column.ca_sum);
        let (q_db, q_dc, memory) = if LINK {
            (
                per_lane!(link_fast.q_db),
                per_lane!(link_fast.q_dc),
                per_lane!(link_memory),
            )
        } else {
            (
                per_lane!(column_fast.q_db),
                per_lane!(column_fast.q_dc),
                per_lane!(column_memory),
            )
        };
        let (rate, half_h) = (per_lane!(fast_rate), per_lane!(slow_half_h));
        macro_rules! slow_lanes {
            ($step:ident) => {
                [
                    per_lane!($step.k[0]),
                    per_lane!($step.k[1]),
                    per_lane!($step.k[2]),
                    per_lane!($step.k[3]),
                    per_lane!($step.k[4]),
                    per_lane!($step.k[5]),
                ]
            };
        }
        let slow = if LINK {
            slow_lanes!(link_slow)
        } else {
            slow_lanes!(column_slow)
        };
        // The kernel's s ds^2 sum c da + the arms' sums.
        let d = _mm512_add_pd(_mm512_mul_pd(_mm512_mul_pd(sds, ds), ca), kd);
        if RAMP {
            // The eight products in one multiply, added block by block.
            let we = _mm512_mul_pd(_mm512_loadu_pd(b.ramp.1.as_ptr().add(j)), ke);
            let mut lanes = [0.0f64; GROUP];
            _mm512_storeu_pd(lanes.as_mut_ptr(), we);
            let mut acc = *soft;
            for v in lanes {
                acc += v;
            }
            *soft = acc;
        }
        // The fast arms: old forces c_i tau_i W, new ones c_i tau_i W'.
        let pw = b.w.as_mut_ptr().add(j);
        let w_old = _mm512_loadu_pd(pw);
        let fast_d = _mm512_add_pd(
            _mm512_mul_pd(_mm512_mul_pd(ds, w_old), q_db),
            _mm512_mul_pd(_mm512_mul_pd(_mm512_mul_pd(inv_s, w_old), w_old), q_dc),
        );
        _mm512_storeu_pd(pw, _mm512_mul_pd(rate, s_ds));
        (_mm512_add_pd(d, fast_d), kh, [memory, half_h], slow)
    }
}
