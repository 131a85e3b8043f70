//! One time step of the chain (MODEL.md 3): the system with the arms
//! eliminated, solved with the contact active set iterated to consistency,
//! then the arms' exact update. O(N x arms), no allocation.

// The node arrays are index-parallel.
#![allow(clippy::needless_range_loop)]

use super::helper::Helper;
use super::integrator::GenAlpha;
use super::model::ChainModel;
use super::passes::{ColumnPass, LinkPass};
use super::state::Chain;
use super::table::ArmTable;
use super::tridiag::{backward, forward, Back, Rows, Sweep};

/// What a step needs besides the chain and the road: the model, the arm
/// table of this step size, the step, the integrator and the solver limits.
#[derive(Debug, Clone, Copy)]
pub struct StepParams<'a> {
    /// The chain's constants.
    pub model: &'a ChainModel,
    /// Arm coefficients for this step size, by temperature bin.
    pub table: &'a ArmTable,
    /// The step, s.
    pub dt_s: f64,
    /// Generalized-alpha parameters (used with inertia only).
    pub integrator: GenAlpha,
    /// Most active-set solves before the step fails.
    pub max_iterations: usize,
    /// A second thread for the link pass (the column pass runs on the
    /// caller's); the numbers do not depend on it. (The tests' switch to
    /// the portable code is per thread: the helper runs the AVX code where
    /// the CPU has it.)
    pub helper: Option<&'a Helper>,
}

/// How the rim is driven in a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum RimDrive {
    /// Total column force equals this load, N.
    Load(f64),
    /// Rim held at this height, m.
    Position(f64),
}

/// What one step did, for the energy balance. Energies in J (per b = 1 m).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepOutcome {
    /// Dissipation of all arms over the step.
    pub dissipation: f64,
    /// Work of the road on the rubber, sum of mean contact force x road rise.
    pub road_work: f64,
    /// Work of the rim load, mean rim force x rim descent.
    pub load_work: f64,
    /// Active-set iterations the step needed.
    pub iterations: usize,
    /// The arm springs' softening work of the Kraus ramp step this step's
    /// arm passes applied ([`Chain::ramp_rescale`]), J; 0 without one.
    pub softening: f64,
}

/// The step failed; the caller adds the velocity.
#[derive(Debug, Clone, PartialEq)]
pub enum StepFailure {
    /// The active set kept changing.
    ActiveSet {
        /// Iterations made.
        iterations: usize,
    },
    /// A non-finite state appeared.
    NonFinite,
    /// Load control with nothing in contact has no equilibrium.
    NoContact,
}

impl Chain {
    /// One step of length `dt` to road heights `w_new`, rim driven by `drive`.
    ///
    /// With inertia (`model.mass_kg > 0`) the node balance is integrated by
    /// generalized-alpha `ga`; without, it is quasi-static.
    pub fn step(
        &mut self,
        params: &StepParams<'_>,
        w_new: &[f64],
        drive: RimDrive,
    ) -> Result<StepOutcome, StepFailure> {
        #[cfg(target_arch = "x86_64")]
        if super::passes::simd() {
            // SAFETY: AVX and FMA are present.
            return unsafe { self.step_avx(params, w_new, drive) };
        }
        self.step_with(params, w_new, drive)
    }

    /// [`Chain::step`] compiled for AVX and FMA: its loops over the nodes
    /// in registers of four (the compiler's vectorisation of the same code:
    /// the same operations, so the same numbers; no product is fused with
    /// an add but the explicit `mul_add`s, which are one rounding anyway).
    ///
    /// # Safety
    /// The CPU must have AVX and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx,fma")]
    unsafe fn step_avx(
        &mut self,
        params: &StepParams<'_>,
        w_new: &[f64],
        drive: RimDrive,
    ) -> Result<StepOutcome, StepFailure> {
        self.step_with(params, w_new, drive)
    }

    /// [`Chain::step`]'s body.
    #[inline(always)]
    fn step_with(
        &mut self,
        params: &StepParams<'_>,
        w_new: &[f64],
        drive: RimDrive,
    ) -> Result<StepOutcome, StepFailure> {
        let StepParams {
            model,
            table,
            dt_s: dt,
            ref integrator,
            max_iterations,
            helper,
        } = *params;
        let ga = integrator;
        assert_eq!(
            (table.fast(), table.slow()),
            (self.fast, self.slow),
            "the chain is laid out for its table"
        );
        let n = self.n;
        // The contact loop keeps these as the next step's old heights.
        assert_eq!(w_new.len(), n, "one road height per node");
        let l0 = model.l0_m;
        let c_asp = model.c_asp;
        let m = model.mass_kg;
        let rim_old = self.rim;
        let rim_force_old = self.rim_force;

        // Inertia: the mass term's diagonal and the known part of its right side.
        let mass_diag = if m > 0.0 {
            ga.mass_diagonal(m, dt)
        } else {
            0.0
        };
        if m > 0.0 {
            ga.mass_rhs(
                m,
                dt,
                (&self.y, &self.vel, &self.acc, &self.f_int),
                &mut self.ws.mass_rhs,
            );
        }

        // The parts of A and b that do not depend on the contact set, in one
        // pass: row j takes link j - 1, then link j (link j joins rows j and
        // j + 1), then the mass term, the order of separate passes per link.
        let nl = n.saturating_sub(1);
        let (kc, hc, kl, hl) = (&self.kc[..n], &self.hc[..n], &self.kl[..nl], &self.hl[..nl]);
        let (diag, rhs, mass_rhs) = (
            &mut self.ws.diag[..n],
            &mut self.ws.rhs[..n],
            &self.ws.mass_rhs[..n],
        );
        let row = |j: usize| {
            let mut d = kc[j] + mass_diag;
            let mut b = -kc[j] * l0 - hc[j];
            if j > 0 {
                d += kl[j - 1];
                b -= hl[j - 1];
            }
            if j < nl {
                d += kl[j];
                b += hl[j];
            }
            if m > 0.0 {
                b += mass_rhs[j];
            }
            (d, b)
        };
        // The end rows with their one link; the rows between, which have
        // both, in a loop without branches (the compiler vectorises it),
        // each the same additions in the same order.
        if n > 0 {
            for j in [0, n - 1] {
                (diag[j], rhs[j]) = row(j);
            }
        }
        if n > 2 {
            let (kc, hc, dg, rh) = (&kc[1..nl], &hc[1..nl], &mut diag[1..nl], &mut rhs[1..nl]);
            let (kl_lo, kl_hi, hl_lo, hl_hi) = (&kl[..nl - 1], &kl[1..], &hl[..nl - 1], &hl[1..]);
            if m > 0.0 {
                let mr = &mass_rhs[1..nl];
                for i in 0..nl - 1 {
                    dg[i] = kc[i] + mass_diag + kl_lo[i] + kl_hi[i];
                    rh[i] = -kc[i] * l0 - hc[i] - hl_lo[i] + hl_hi[i] + mr[i];
                }
            } else {
                for i in 0..nl - 1 {
                    dg[i] = kc[i] + mass_diag + kl_lo[i] + kl_hi[i];
                    rh[i] = -kc[i] * l0 - hc[i] - hl_lo[i] + hl_hi[i];
                }
            }
        }
        // Four partial sums: a single one is a chain of dependent adds.
        let mut part = [0.0f64; 4];
        let (kc4, kc_rest) = kc.as_chunks::<4>();
        let (hc4, hc_rest) = hc.as_chunks::<4>();
        for (k, h) in kc4.iter().zip(hc4) {
            for l in 0..4 {
                part[l] += h[l] + k[l] * l0;
            }
        }
        for (l, (k, h)) in kc_rest.iter().zip(hc_rest).enumerate() {
            part[l] += h + k * l0;
        }
        let fixed = (part[0] + part[1]) + (part[2] + part[3]);

        // Active set: start from the nodes the road reaches at their heights
        // extrapolated from the last two steps (at the first step, the old
        // heights and the old contacts). The converged set does not depend on
        // the start; a start near it saves solves (about 3 instead of 6.5).
        // Where the stiffnesses moved since the last solve (heating, Kraus
        // ramps), a node in contact takes the mean of two extrapolations of
        // its overlap d = w - y: of its height, as a free node's (d' = w' -
        // (2 y - y_before)), and of the overlap itself, as rubber that
        // follows the road (2 d - d_before). The first misses where the
        // road's motion bends (past a peak it lifts nodes that stay
        // pressed), the second where the rubber cannot follow the road;
        // flash-heated rubber follows more, and at 30 m/s the mean takes
        // 16 % fewer solves. Without heating and ramps it saves 1 %, less
        // than its two more streams cost (README, the twelfth round).
        let (y, y_before, active, w_new) = (
            &self.y[..n],
            &self.ws.y_new[..n],
            &mut self.active[..n],
            &w_new[..n],
        );
        if self.ws.has_previous && self.stiffness_changed {
            // After the last step's swap, y_new holds the heights before it,
            // w_prev the road before it.
            let (w, w_before) = (&self.w[..n], &self.ws.w_prev[..n]);
            for j in 0..n {
                let free = w_new[j] - (2.0 * y[j] - y_before[j]);
                let follows = 2.0 * (w[j] - y[j]) - (w_before[j] - y_before[j]);
                active[j] = if active[j] {
                    0.5 * (free + follows) > 0.0
                } else {
                    free >= 0.0
                };
            }
        } else if self.ws.has_previous {
            for j in 0..n {
                let predicted = 2.0 * y[j] - y_before[j];
                active[j] = w_new[j] >= predicted;
            }
        } else {
            for j in 0..n {
                active[j] = active[j] || w_new[j] >= y[j];
            }
        }
        // A q = kc changes only where the pivots do while kc and kl stand
        // (always without heating and Kraus ramps): the first sweep keeps
        // the rest of q.
        let stiffness_stands = !self.stiffness_changed;
        #[cfg(debug_assertions)]
        {
            let (kc_seen, kl_seen) = &mut self.ws.seen;
            let same =
                |a: &[f64], b: &[f64]| a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits());
            if stiffness_stands {
                assert!(
                    same(kc_seen, &self.kc) && same(kl_seen, &self.kl),
                    "kc or kl changed without Chain::stiffness_changed"
                );
            }
            kc_seen.copy_from_slice(&self.kc);
            kl_seen.copy_from_slice(&self.kl);
        }
        self.stiffness_changed = false;
        let mut iterations = 0;
        // After the first solve of a step (a new right side everywhere), only
        // the contact set changes: the re-solves sweep around its changes.
        let mut full = true;
        loop {
            iterations += 1;
            if iterations > max_iterations {
                return Err(StepFailure::ActiveSet {
                    iterations: max_iterations,
                });
            }
            if matches!(drive, RimDrive::Load(_)) && m == 0.0 && !self.active.iter().any(|&a| a) {
                // Under load control something must touch: start from the
                // node nearest to the road at the latest estimate.
                let estimate = if iterations == 1 {
                    &self.y
                } else {
                    &self.ws.y_new
                };
                let nearest = (0..n)
                    .max_by(|&a, &b| (w_new[a] - estimate[a]).total_cmp(&(w_new[b] - estimate[b])))
                    .ok_or(StepFailure::NoContact)?;
                self.active[nearest] = true;
                full = true;
            }
            forward(
                (!full).then_some(&self.ws.changes[..]),
                c_asp,
                w_new,
                &self.active,
                Rows {
                    diag: &self.ws.diag,
                    rhs: &self.ws.rhs,
                    kc: &self.kc,
                    kl: &self.kl,
                    // A re-solve changes no stiffness.
                    stiffness_stands: stiffness_stands || !full,
                },
                Sweep {
                    cp: &mut self.ws.cp,
                    inv: &mut self.ws.inv,
                    dprev: &mut self.ws.dprev,
                    pf: &mut self.ws.pf,
                    qf: &mut self.ws.qf,
                },
                &mut self.ws.windows,
            );
            let (kp, kq) = backward(
                &self.ws.windows,
                &self.kc,
                &self.ws.cp,
                &self.ws.pf,
                &self.ws.qf,
                Back {
                    p: &mut self.ws.p,
                    q: &mut self.ws.q,
                    kp: &mut self.ws.kp_block,
                    kq: &mut self.ws.kq_block,
                    dirty_p: &mut self.ws.dirty_p,
                    dirty_q: &mut self.ws.dirty_q,
                },
            );
            // The rim: y = p + R q; load control closes sum_j f_col_j = F.
            let rim = match drive {
                RimDrive::Position(r) => r,
                RimDrive::Load(force) => (force - fixed - kp) / kq,
            };
            if !rim.is_finite() {
                return Err(StepFailure::NonFinite);
            }
            self.ws.changes.clear();
            let (p, q, y_new, active) = (
                &self.ws.p[..n],
                &self.ws.q[..n],
                &mut self.ws.y_new[..n],
                &mut self.active[..n],
            );
            // The new heights and the contact flips in one pass, eight rows
            // at a time: a group is looked at row by row only when a flag
            // flips in it (rarely: about 1 in 200 rows a solve).
            let changes = &mut self.ws.changes;
            let mut flips =
                |j0: usize, y: &mut [f64], p: &[f64], q: &[f64], w: &[f64], a: &mut [bool]| {
                    let mut any = false;
                    for l in 0..y.len() {
                        y[l] = p[l] + rim * q[l];
                        any |= (w[l] - y[l] > 0.0) != a[l];
                    }
                    if any {
                        record_flips(j0, y, w, a, changes);
                    }
                };
            let whole = n - n % 8;
            for j in (0..whole).step_by(8) {
                let r = j..j + 8;
                flips(
                    j,
                    &mut y_new[r.clone()],
                    &p[r.clone()],
                    &q[r.clone()],
                    &w_new[r.clone()],
                    &mut active[r],
                );
            }
            flips(
                whole,
                &mut y_new[whole..],
                &p[whole..],
                &q[whole..],
                &w_new[whole..],
                &mut active[whole..],
            );
            if self.ws.changes.is_empty() {
                self.rim = rim;
                break;
            }
            full = false;
        }

        // Inertia bookkeeping (Newmark relations).
        if m > 0.0 {
            ga.advance(dt, &self.y, &self.ws.y_new, &mut self.vel, &mut self.acc);
        }

        // Arms: exact update, dissipation, and next step's history, fused in
        // one pass over the arm states; columns and links are independent
        // and may run on two threads. Each pass sums its own totals in a
        // fixed order, so the numbers do not depend on that choice.
        let columns = ColumnPass {
            model,
            table,
            rim: self.rim,
            y_new: &self.ws.y_new,
            bins: &self.bin_col,
            scale: &self.scale,
            stride: self.stride,
            u: &mut self.u,
            range: self
                .track_range
                .then_some((&mut self.u_min[..], &mut self.u_max[..])),
            f: &mut self.f_col,
            w: &mut self.w_col,
            diss: &mut self.diss_col,
            stiffness: &self.kc,
            history: &mut self.hc,
            totals: &mut self.col_total,
            ramp: self
                .ramp
                .pending
                .then_some((&self.ramp.r_col[..], &self.ramp.k_col[..])),
            inv_c_wide: &self.inv_c_wide,
            g: &mut self.g_col,
            slow: (self.slow > 0).then_some(self.slow_sums[0]),
        };
        let links = LinkPass {
            model,
            table,
            y: &self.y,
            y_new: &self.ws.y_new,
            bins: &self.bin_link,
            scale: &self.link_s,
            stride: self.stride,
            f: &mut self.f_link,
            w: &mut self.w_link,
            diss: &mut self.diss_link,
            history: &mut self.hl,
            ramp: self
                .ramp
                .pending
                .then_some((&self.ramp.r_link[..], &self.ramp.k_link[..])),
            inv_c_wide: &self.inv_c_wide,
            g: &mut self.g_link,
            slow: (self.slow > 0).then_some(self.slow_sums[1]),
        };
        let (col, (diss_link, soft_link)) = if let Some(helper) = helper {
            helper.join(move || columns.run(), move || links.run())
        } else {
            (columns.run(), links.run())
        };
        self.ramp.pending = false;
        self.col_total_valid = true;
        if self.slow > 0 {
            // The hottest bin's reduced step: no column or link went further.
            self.xi += 2.0 * table.row(self.bin_hot).slow_half_h;
        }
        let (dissipation, rim_force) = (col.dissipation + diss_link, col.rim_force);
        let softening = col.softening + soft_link;

        // Contact forces and the road's work (trapezoid in the road's rise).
        std::mem::swap(&mut self.ws.w_prev, &mut self.w);
        std::mem::swap(&mut self.ws.fc_prev, &mut self.fc);
        std::mem::swap(&mut self.y, &mut self.ws.y_new);
        self.ws.has_previous = true;
        let mut part = [0.0f64; 4];
        let (w, y, active, fc, fc_prev, w_prev) = (
            &mut self.w[..n],
            &self.y[..n],
            &self.active[..n],
            &mut self.fc[..n],
            &self.ws.fc_prev[..n],
            &self.ws.w_prev[..n],
        );
        // Four rows at a time on arrays of four (the partial sums stay in
        // registers, not in memory between rows; arrays, not slices, so the
        // compiler knows the four and puts them in one register), the force
        // chosen without a branch, the new heights kept as the loop reads
        // them (no copy of its own); the same operations per row, the same
        // sums. (A macro, not a closure: a closure this long is not
        // inlined, and a closure does not inherit the step's target
        // features.)
        macro_rules! contact {
            ($fc:expr, $w:expr, $wn:expr, $y:expr, $a:expr, $fp:expr, $wp:expr) => {{
                let (fc, w, wn, y, a, fp, wp) = ($fc, $w, $wn, $y, $a, $fp, $wp);
                for l in 0..fc.len() {
                    w[l] = wn[l];
                    let f = c_asp * (wn[l] - y[l]);
                    fc[l] = if a[l] { f } else { 0.0 };
                    part[l] += 0.5 * (fp[l] + fc[l]) * (wn[l] - wp[l]);
                }
            }};
        }
        let whole = n - n % 4;
        // The fours of rows the AVX code took (all of them), or none.
        let mut first = 0;
        #[cfg(target_arch = "x86_64")]
        if super::passes::simd() {
            // SAFETY: AVX is present.
            unsafe {
                contact_avx(
                    c_asp,
                    (&w_new[..whole], &y[..whole], &active[..whole]),
                    (&fc_prev[..whole], &w_prev[..whole]),
                    (&mut fc[..whole], &mut w[..whole]),
                    &mut part,
                )
            };
            first = whole / 4;
        }
        let (fc4, fc_t) = fc.as_chunks_mut::<4>();
        let (w4, w_t) = w.as_chunks_mut::<4>();
        let (wn4, wn_t) = w_new.as_chunks::<4>();
        let (y4, y_t) = y.as_chunks::<4>();
        let (a4, a_t) = active.as_chunks::<4>();
        let (fp4, fp_t) = fc_prev.as_chunks::<4>();
        let (wp4, wp_t) = w_prev.as_chunks::<4>();
        for k in first..whole / 4 {
            contact!(
                &mut fc4[k],
                &mut w4[k],
                &wn4[k],
                &y4[k],
                &a4[k],
                &fp4[k],
                &wp4[k]
            );
        }
        contact!(fc_t, w_t, wn_t, y_t, a_t, fp_t, wp_t);
        let road_work = (part[0] + part[1]) + (part[2] + part[3]);
        if m > 0.0 {
            self.update_internal_forces(model);
        }
        self.rim_force = rim_force;
        let load_work = 0.5 * (rim_force_old + rim_force) * (rim_old - self.rim);
        if !(dissipation.is_finite() && road_work.is_finite()) {
            return Err(StepFailure::NonFinite);
        }
        Ok(StepOutcome {
            dissipation,
            road_work,
            load_work,
            iterations,
            softening,
        })
    }
}

/// The rows of a group (from row `j0`) whose contact flips: each pushed to
/// `changes` in order and its flag set to whether the road `w` is above
/// its height `y`. Out of line and cold (a group flips rarely), so that
/// the heights loop keeps its values in registers rather than spilling
/// them for this path.
#[cold]
#[inline(never)]
fn record_flips(j0: usize, y: &[f64], w: &[f64], a: &mut [bool], changes: &mut Vec<usize>) {
    for l in 0..y.len() {
        let now = w[l] - y[l] > 0.0;
        if now != a[l] {
            changes.push(j0 + l);
            a[l] = now;
        }
    }
}

/// The contact loop of [`Chain::step`] on its first `fc.len()` rows (a
/// multiple of four) in AVX registers, four rows to a register: the
/// contact force `c_asp (w' - y)` where the row is active, else +0 (a
/// mask of the flags, where the portable code chooses), the road's
/// heights kept, and each lane's partial sum of `0.5 (f_prev + f) (w' -
/// w)` the same operations in the same order (no fused multiply-add), so
/// the same numbers.
///
/// # Safety
/// The CPU must have AVX; every slice must be as long as `fc`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn contact_avx(
    c_asp: f64,
    (w_new, y, active): (&[f64], &[f64], &[bool]),
    (fc_prev, w_prev): (&[f64], &[f64]),
    (fc, w): (&mut [f64], &mut [f64]),
    part: &mut [f64; 4],
) {
    use std::arch::x86_64::*;
    let n = fc.len();
    assert!(
        n % 4 == 0
            && [
                w_new.len(),
                y.len(),
                active.len(),
                fc_prev.len(),
                w_prev.len(),
                w.len()
            ]
            .iter()
            .all(|&l| l == n),
        "whole registers of rows"
    );
    // SAFETY: AVX is present (the caller's contract); every load and store
    // is of four values (four flags) at j..j + 4 <= n, unaligned.
    unsafe {
        let (vc, half, zero) = (
            _mm256_set1_pd(c_asp),
            _mm256_set1_pd(0.5),
            _mm256_setzero_pd(),
        );
        let mut acc = _mm256_loadu_pd(part.as_ptr());
        let ld = |a: &[f64], j: usize| _mm256_loadu_pd(a.as_ptr().add(j));
        for j in (0..n).step_by(4) {
            let wn = ld(w_new, j);
            _mm256_storeu_pd(w.as_mut_ptr().add(j), wn);
            let f = _mm256_mul_pd(vc, _mm256_sub_pd(wn, ld(y, j)));
            // The four flags (bytes 0 or 1) as doubles, then as a mask.
            let flags = (active.as_ptr().add(j) as *const i32).read_unaligned();
            let on = _mm256_cvtepi32_pd(_mm_cvtepu8_epi32(_mm_cvtsi32_si128(flags)));
            let f = _mm256_and_pd(_mm256_cmp_pd::<_CMP_NEQ_UQ>(on, zero), f);
            _mm256_storeu_pd(fc.as_mut_ptr().add(j), f);
            let mean = _mm256_mul_pd(half, _mm256_add_pd(ld(fc_prev, j), f));
            acc = _mm256_add_pd(acc, _mm256_mul_pd(mean, _mm256_sub_pd(wn, ld(w_prev, j))));
        }
        _mm256_storeu_pd(part.as_mut_ptr(), acc);
    }
}

#[cfg(test)]
mod tests;
