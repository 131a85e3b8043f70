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

/// The passes' loop over their blocks j = `start`, `start` + 4, ... below
/// `n`: a whole group's arms in one kernel call where its eight blocks
/// share a bin ([`eight_arms`]), each half group's otherwise
/// ([`four_arms`]), the row cache `(bin, row)` kept through `table` and
/// `bins`. `before!(j)` and `after!(j, x, rows, same, sums)` are the
/// calling pass's own work on blocks j..j + 4 before and after their arms
/// (a macro, not a function: they are the pass's macros over its local
/// slices, and a closure would not inherit its target features).
#[cfg(target_arch = "x86_64")]
macro_rules! group_loop {
    (
        ($start:ident, $n:expr),
        ($table:expr, $bins:expr, $bin:ident, $row:ident),
        ($f:expr, $stride:expr, $ratios:expr, $inv_c_wide:expr)
    ) => {
        while $start + 4 <= $n {
            let j = $start;
            if j % GROUP == 0
                && j + GROUP <= $n
                && one_bin($table, $bins, j, (&mut $bin, &mut $row))
            {
                let (x0, x1) = (before!(j), before!(j + HALF));
                let sums = eight_arms::<RAMP>(
                    &$row.column,
                    (&mut *$f, $stride, j),
                    (x0[4], x1[4]),
                    $ratios,
                    $inv_c_wide,
                );
                after!(j, x0, [$row; 4], true, sums[0]);
                after!(j + HALF, x1, [$row; 4], true, sums[1]);
                $start += GROUP;
                continue;
            }
            let x = before!(j);
            let (rows, same) = four_rows($table, $bins, (&mut $bin, &mut $row), j);
            let sums = four_arms::<RAMP>(
                (rows, same),
                (&mut *$f, $stride, j),
                x[4],
                $ratios,
                $inv_c_wide,
            );
            after!(j, x, rows, same, sums);
            $start += 4;
        }
    };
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

#[cfg(test)]
thread_local! {
    /// Run the step's portable code on this thread (tests only).
    pub(super) static PORTABLE: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
    /// The groups of eight the passes' AVX code ran in one kernel call on
    /// this thread (tests only: that the code the tests compare ran).
    pub(super) static EIGHT: std::cell::Cell<usize> = const { std::cell::Cell::new(0) };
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
    /// 1 / c_i per arm in state (the ramp's energy weights), each eight
    /// times over (`arm::group_times`).
    pub(super) inv_c_wide: &'a [arm::ArmCoef],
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

    /// The kernel of [`column_variant`]'s copy: `SIMD` 0 is the portable
    /// code, 1 the AVX code; `RANGE` and `SLOW` say whether `range` and
    /// `slow` are set (a range set otherwise panics).
    ///
    /// # Safety
    /// With `SIMD` 1 the CPU must have AVX and FMA.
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
            // Columns four at a time, one per lane, their arms eight at a
            // time where a whole group lies in one bin ([`arm::group8`]),
            // four otherwise ([`arm::group4`]), and the rest of the update,
            // each lane the operations of the per-column code below in its
            // order, its partial sums too (bitwise its numbers).
            // SAFETY: AVX and FMA are present (the caller's contract); every
            // load and store is of four values inside the sliced arrays
            // (j + 4 <= n), unaligned. The arm kernels take each group's
            // forces without a check.
            assert!(
                f.len() >= arm::state_len(whole, stride),
                "the arm state holds every group"
            );
            unsafe {
                let (vrim, vl0) = (_mm256_set1_pd(rim), _mm256_set1_pd(l0));
                let (mut vdiss, mut vforce) = (_mm256_setzero_pd(), _mm256_setzero_pd());
                // Columns j..j + 4 before their arms: [u', u' - u, s, 1/s, s du].
                // (Macros, not closures: a closure would not inherit the
                // pass's target features.)
                macro_rules! before {
                    ($j:expr) => {{
                        let j = $j;
                        let u_new = _mm256_add_pd(
                            _mm256_sub_pd(_mm256_loadu_pd(y_new.as_ptr().add(j)), vrim),
                            vl0,
                        );
                        let du = _mm256_sub_pd(u_new, _mm256_loadu_pd(u.as_ptr().add(j)));
                        let s = _mm256_loadu_pd(scale.as_ptr().add(j));
                        let inv_s = _mm256_div_pd(_mm256_set1_pd(1.0), s);
                        [u_new, du, s, inv_s, _mm256_mul_pd(s, du)]
                    }};
                }
                // Columns j..j + 4 after their arms (rows, whether all four
                // share the first, and the arms' sums in f64).
                macro_rules! after {
                    ($j:expr, $x:expr, $rows:expr, $same:expr, $sums:expr) => {{
                        let j = $j;
                        let [u_new, du, s, inv_s, sds] = $x;
                        let (d, h, [memory, hh], k) = four_after::<RAMP, false>(
                            ($rows, $same),
                            j,
                            [du, sds, inv_s, inv_s, sds],
                            $sums,
                            (&mut *w, weights),
                            &mut soft,
                        );
                        let mut hist_new =
                            _mm256_sub_pd(h, _mm256_mul_pd(_mm256_mul_pd(s, memory), u_new));
                        let mut d = d;
                        if SLOW {
                            let u0 = _mm256_loadu_pd(u.as_ptr().add(j));
                            let pg = g.as_mut_ptr().add(j);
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
                    }};
                }
                group_loop!(
                    (start, n),
                    (self.table, bins, bin, row),
                    (f, stride, ratios, self.inv_c_wide)
                );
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
                self.inv_c_wide,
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
    /// 1 / c_i per arm in state of the column springs (the ramp's energy
    /// weights), each eight times over (`arm::group_times`).
    pub(super) inv_c_wide: &'a [arm::ArmCoef],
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
            // Links as the column pass takes its columns.
            // SAFETY: AVX and FMA are present (the caller's contract); every
            // load and store is of four values inside the sliced arrays
            // (j + 4 <= nl, and y, y_new have nl + 1), unaligned. The arm
            // kernels take each group's forces without a check.
            assert!(
                f.len() >= arm::state_len(whole, stride),
                "the arm state holds every group"
            );
            unsafe {
                let (vratio, vinv_ratio) = (_mm256_set1_pd(ratio), _mm256_set1_pd(inv_ratio));
                let mut vdiss = _mm256_setzero_pd();
                let at = |a: &[f64], k: usize| a.as_ptr().add(k);
                // Links j..j + 4 before their arms: [d_old, d_new, s, 1/s,
                // the kernel's s ds: s ratio (d_new - d_old)].
                macro_rules! before {
                    ($j:expr) => {{
                        let j = $j;
                        let d_old =
                            _mm256_sub_pd(_mm256_loadu_pd(at(y, j + 1)), _mm256_loadu_pd(at(y, j)));
                        let d_new = _mm256_sub_pd(
                            _mm256_loadu_pd(at(y_new, j + 1)),
                            _mm256_loadu_pd(at(y_new, j)),
                        );
                        let s = _mm256_loadu_pd(at(scale, j));
                        let inv_s = _mm256_div_pd(_mm256_set1_pd(1.0), s);
                        let dd = _mm256_sub_pd(d_new, d_old);
                        [
                            d_old,
                            d_new,
                            s,
                            inv_s,
                            _mm256_mul_pd(_mm256_mul_pd(s, vratio), dd),
                        ]
                    }};
                }
                macro_rules! after {
                    ($j:expr, $x:expr, $rows:expr, $same:expr, $sums:expr) => {{
                        let j = $j;
                        let [d_old, d_new, s, inv_s, sds] = $x;
                        let dd = _mm256_sub_pd(d_new, d_old);
                        // The kernel's inverse scale is inv_s / ratio.
                        let inv_k = _mm256_mul_pd(inv_s, vinv_ratio);
                        let (d, h, [memory, hh], k) = four_after::<RAMP, true>(
                            ($rows, $same),
                            j,
                            [dd, sds, inv_k, inv_s, _mm256_mul_pd(s, dd)],
                            $sums,
                            (&mut *w, weights),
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
                    }};
                }
                group_loop!(
                    (start, nl),
                    (self.table, bins, bin, row),
                    (f, stride, ratios, self.inv_c_wide)
                );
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
                self.inv_c_wide,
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

/// Whether blocks j..j + 8 (a whole group) all lie in one temperature bin,
/// from two compares of the eight in registers; if so the row cache
/// `(bin, row)` is left at it.
///
/// # Safety
/// The CPU must have AVX, and `bins` must hold j + 8 values.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn one_bin<'t>(
    table: &'t ArmTable,
    bins: &[u32],
    j: usize,
    (bin, row): (&mut u32, &mut &'t super::arm::ArmRow),
) -> bool {
    use std::arch::x86_64::*;
    debug_assert!(j + GROUP <= bins.len());
    // SAFETY: passed on from the caller.
    unsafe {
        let b0 = *bins.get_unchecked(j);
        let first = _mm_set1_epi32(b0 as i32);
        let p = bins.as_ptr().add(j) as *const __m128i;
        let eq = _mm_and_si128(
            _mm_cmpeq_epi32(_mm_loadu_si128(p), first),
            _mm_cmpeq_epi32(_mm_loadu_si128(p.add(1)), first),
        );
        if _mm_movemask_epi8(eq) != 0xFFFF {
            return false;
        }
        if b0 != *bin {
            *bin = b0;
            *row = table.row(b0);
        }
        true
    }
}

/// The rows of blocks j..j + 4 (j a multiple of four) and whether all
/// four share the first, through the pass's row cache `(bin, row)`.
///
/// # Safety
/// The CPU must have AVX, and `bins` must hold j + 4 values.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn four_rows<'t>(
    table: &'t ArmTable,
    bins: &[u32],
    (bin, row): (&mut u32, &mut &'t super::arm::ArmRow),
    j: usize,
) -> ([&'t super::arm::ArmRow; 4], bool) {
    use std::arch::x86_64::*;
    // SAFETY: passed on from the caller.
    unsafe {
        // Most groups lie in the last group's bin: one compare of the four
        // in a register.
        let in_bin = _mm_movemask_epi8(_mm_cmpeq_epi32(
            _mm_loadu_si128(bins.as_ptr().add(j) as *const __m128i),
            _mm_set1_epi32(*bin as i32),
        )) == 0xFFFF;
        if in_bin {
            return ([*row; 4], true);
        }
        let mut rows = [*row; 4];
        for (c, r) in rows.iter_mut().enumerate() {
            let b = *bins.get_unchecked(j + c);
            if b != *bin {
                *bin = b;
                *row = table.row(b);
            }
            *r = *row;
        }
        let same = std::ptr::eq(rows[0], rows[1])
            && std::ptr::eq(rows[0], rows[2])
            && std::ptr::eq(rows[0], rows[3]);
        (rows, same)
    }
}

/// The arms of blocks j..j + 4 ([`arm::group4`], in `rows`, `same` if all
/// four are the first), the kernel's s ds `sds` per lane and the ramp's
/// `ratios` (`RAMP` only): the kernel's sums per lane in f64.
///
/// # Safety
/// The CPU must have AVX and FMA, and blocks j..j + 4 must be in the arrays
/// (their forces in `f`, which is not checked here).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn four_arms<const RAMP: bool>(
    (rows, same): ([&super::arm::ArmRow; 4], bool),
    (f, stride, j): (&mut [arm::ArmForce], usize, usize),
    sds: std::arch::x86_64::__m256d,
    ratios: &[f64],
    inv_c_wide: &[arm::ArmCoef],
) -> [std::arch::x86_64::__m256d; 4] {
    use std::arch::x86_64::*;
    // SAFETY: passed on from the caller.
    unsafe {
        let r = if RAMP {
            _mm256_cvtpd_ps(_mm256_loadu_pd(ratios.as_ptr().add(j)))
        } else {
            _mm_set1_ps(1.0)
        };
        let group = std::slice::from_raw_parts_mut(
            f.as_mut_ptr().add(arm::block_at(stride, j)),
            arm::half_len(stride),
        );
        let passes = rows.map(|r| &r.column);
        let sds = _mm256_cvtpd_ps(sds);
        let sums = if same {
            arm::group4::<RAMP, true>(passes, group, sds, r, inv_c_wide)
        } else {
            arm::group4::<RAMP, false>(passes, group, sds, r, inv_c_wide)
        };
        // (Not `map`: a closure would not inherit the target features.)
        let [a, b, c, d] = sums;
        [
            _mm256_cvtps_pd(a),
            _mm256_cvtps_pd(b),
            _mm256_cvtps_pd(c),
            _mm256_cvtps_pd(d),
        ]
    }
}

/// The arms of the whole group of blocks j..j + 8 in one row `pass`
/// ([`arm::group8`]), the kernel's s ds of its two halves `sds` and the
/// ramp's `ratios` (`RAMP` only): the kernel's sums per lane in f64, of the
/// first half and of the second.
///
/// # Safety
/// The CPU must have AVX and FMA, and blocks j..j + 8 must be in the arrays
/// (their forces in `f`, which is not checked here).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn eight_arms<const RAMP: bool>(
    pass: &arm::ArmPass,
    (f, stride, j): (&mut [arm::ArmForce], usize, usize),
    sds: (std::arch::x86_64::__m256d, std::arch::x86_64::__m256d),
    ratios: &[f64],
    inv_c_wide: &[arm::ArmCoef],
) -> [[std::arch::x86_64::__m256d; 4]; 2] {
    use std::arch::x86_64::*;
    // SAFETY: passed on from the caller.
    unsafe {
        #[cfg(test)]
        EIGHT.with(|e| e.set(e.get() + 1));
        // (Macros, not closures: a closure would not inherit the target
        // features.)
        macro_rules! narrow {
            ($lo:expr, $hi:expr) => {
                _mm256_set_m128(_mm256_cvtpd_ps($hi), _mm256_cvtpd_ps($lo))
            };
        }
        macro_rules! halves {
            ($x:expr) => {{
                let x = $x;
                (
                    _mm256_cvtps_pd(_mm256_castps256_ps128(x)),
                    _mm256_cvtps_pd(_mm256_extractf128_ps::<1>(x)),
                )
            }};
        }
        let r = if RAMP {
            let p = ratios.as_ptr().add(j);
            narrow!(_mm256_loadu_pd(p), _mm256_loadu_pd(p.add(HALF)))
        } else {
            _mm256_set1_ps(1.0)
        };
        let group = std::slice::from_raw_parts_mut(
            f.as_mut_ptr().add(arm::block_at(stride, j)),
            GROUP * stride,
        );
        let sums = arm::group8::<RAMP>(pass, group, narrow!(sds.0, sds.1), r, inv_c_wide);
        let (db, dc, h, e) = (
            halves!(sums[0]),
            halves!(sums[1]),
            halves!(sums[2]),
            halves!(sums[3]),
        );
        [[db.0, dc.0, h.0, e.0], [db.1, dc.1, h.1, e.1]]
    }
}

/// Blocks j..j + 4 of the column pass (`LINK` false) or the link pass
/// after their arms: the arms' `sums` per lane (sum db f, sum (dc/c) f^2,
/// sum a f', a ramp's sum f^2 inv_c, in f64) combined as the per-block code
/// combines them, and the lumped fast arms, each lane the per-block code's
/// operations in its order; `rows` are the four blocks' rows (`same` if
/// all are the first). `x` is [ds, the kernel's s ds, its 1/s, the block's
/// 1/s, the block's s ds] per lane (a link's kernel runs at its scale
/// times `link_ratio`). Returns (dissipation J, history sum a f' N, [the
/// rows' history coefficients of the new stretch N/m, their half reduced
/// steps s], their slow arms' [`SlowStep`](super::arm::SlowStep)
/// coefficients) per lane; adds the ramp's softening (`weights`) to `soft`
/// block by block, and stores the new fast factors in `w`.
///
/// # Safety
/// The CPU must have AVX and FMA, and blocks j..j + 4 must be in `w` and
/// `weights` (`RAMP`).
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn four_after<const RAMP: bool, const LINK: bool>(
    (rows, same): ([&super::arm::ArmRow; 4], bool),
    j: usize,
    x: [std::arch::x86_64::__m256d; 5],
    sums: [std::arch::x86_64::__m256d; 4],
    (w, weights): (&mut [f64], &[f64]),
    soft: &mut f64,
) -> (
    std::arch::x86_64::__m256d,
    std::arch::x86_64::__m256d,
    [std::arch::x86_64::__m256d; 2],
    [std::arch::x86_64::__m256d; 6],
) {
    use std::arch::x86_64::*;
    let [ds, sds, inv_k, inv_s, s_ds] = x;
    let [s_db, s_dc, s_h, s_e] = sums;
    // SAFETY: passed on from the caller.
    unsafe {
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
        // s ds^2 sum c da + (ds sum db f + (1/s) sum (dc/c) f^2).
        let kd = _mm256_add_pd(_mm256_mul_pd(ds, s_db), _mm256_mul_pd(inv_k, s_dc));
        let d = _mm256_add_pd(_mm256_mul_pd(_mm256_mul_pd(sds, ds), ca), kd);
        if RAMP {
            // The four products in one multiply (each rounds as the
            // per-block one), added to the sum block by block in order.
            let we = _mm256_mul_pd(_mm256_loadu_pd(weights.as_ptr().add(j)), s_e);
            let (lo, hi) = (_mm256_castpd256_pd128(we), _mm256_extractf128_pd::<1>(we));
            let mut acc = _mm_set_sd(*soft);
            acc = _mm_add_sd(acc, lo);
            acc = _mm_add_sd(acc, _mm_unpackhi_pd(lo, lo));
            acc = _mm_add_sd(acc, hi);
            acc = _mm_add_sd(acc, _mm_unpackhi_pd(hi, hi));
            *soft = _mm_cvtsd_f64(acc);
        }
        // The fast arms: old forces c_i tau_i W, new ones c_i tau_i W'.
        let pw = w.as_mut_ptr().add(j);
        let w_old = _mm256_loadu_pd(pw);
        let fast_d = _mm256_add_pd(
            _mm256_mul_pd(_mm256_mul_pd(ds, w_old), q_db),
            _mm256_mul_pd(_mm256_mul_pd(_mm256_mul_pd(inv_s, w_old), w_old), q_dc),
        );
        let w_new = _mm256_mul_pd(rate, s_ds);
        _mm256_storeu_pd(pw, w_new);
        (_mm256_add_pd(d, fast_d), s_h, [memory, half_h], slow)
    }
}
