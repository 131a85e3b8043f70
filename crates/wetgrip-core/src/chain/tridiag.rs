//! The bordered tridiagonal solve of a step (MODEL.md 3): with the arms
//! eliminated, the node heights y = p + R q solve A p = b and A q = kc, A
//! tridiagonal in the nodes (columns, links, contact springs, mass), and the
//! rim R closes the load. Pure functions over slices; re-solves after a
//! contact change sweep only windows around the changes, bitwise as a solve
//! from scratch.

/// The rows of the bordered tridiagonal system that do not depend on contact.
pub(super) struct Rows<'a> {
    pub(super) diag: &'a [f64],
    pub(super) rhs: &'a [f64],
    pub(super) kc: &'a [f64],
    pub(super) kl: &'a [f64],
}

/// The forward elimination's outputs: super-diagonal factors and the two
/// eliminated right sides, with the pivots' inverses and the diagonal they
/// came from, kept across solves.
pub(super) struct Sweep<'a> {
    pub(super) cp: &'a mut [f64],
    pub(super) inv: &'a mut [f64],
    pub(super) dprev: &'a mut [f64],
    pub(super) pf: &'a mut [f64],
    pub(super) qf: &'a mut [f64],
}

/// Forward elimination of the Thomas algorithm for A p = b and A q = kc,
/// contact springs `c_asp` added on the active rows. A is a diagonally
/// dominant M-matrix: no pivoting. Each pivot's inverse is
/// 1 / (d_j - kl_(j-1)^2 i_(j-1)); the rows go in pairs from an even row,
/// the second row's pivot, eliminated right sides and (in [`backward`])
/// unknowns each computed from the row before the pair in one step
/// ([`Elim::pair`], [`Elim::right_sides`]), so each dependency chain has
/// one step per two rows: where the pivots are new the sweep is bound by
/// the chain of one fused multiply-add and one division per pair.
/// Compiled for FMA where the CPU has it (`f64::mul_add` is one rounding
/// everywhere, so the numbers do not depend on it).
///
/// The pivots depend on the diagonal and the links, and a link enters the
/// diagonals of both its rows (a change of it that leaves them bitwise the
/// same is lost in their rounding: those rows keep their old pivots, off
/// by no more than that rounding): where a row's diagonal and the
/// row above's pivot and factor are bitwise what the last solve saw, its pivot inverse
/// and factor are reused, so the division chain runs only where the contact
/// set or the stiffnesses changed (and until its effect has died out to the
/// last bit). The results are bitwise those of a full sweep.
///
/// With `changes` (the rows whose contact flipped since the last sweep, in
/// order; nothing else changed), only windows are swept: each starts at a
/// changed row's pair and ends at the first pair past the changes it met
/// whose outputs come out bitwise as before (every later row would too, up
/// to the next change). The windows swept, `[start, end)` with `start`
/// even and `end` the matching pair's first row or n, are left in
/// `windows`. Without, every row is swept.
#[inline(never)]
pub(super) fn forward(
    changes: Option<&[usize]>,
    c_asp: f64,
    w: &[f64],
    active: &[bool],
    r: Rows<'_>,
    s: Sweep<'_>,
    windows: &mut Vec<(usize, usize)>,
) {
    #[cfg(target_arch = "x86_64")]
    if super::passes::simd() {
        // SAFETY: FMA is present.
        return unsafe { forward_fma(changes, c_asp, w, active, r, s, windows) };
    }
    forward_with(changes, c_asp, w, active, r, s, windows)
}

/// [`forward`] compiled for FMA (the same numbers).
///
/// # Safety
/// The CPU must have FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "fma")]
unsafe fn forward_fma(
    changes: Option<&[usize]>,
    c_asp: f64,
    w: &[f64],
    active: &[bool],
    r: Rows<'_>,
    s: Sweep<'_>,
    windows: &mut Vec<(usize, usize)>,
) {
    forward_with(changes, c_asp, w, active, r, s, windows)
}

/// [`forward`]'s body.
#[inline(always)]
fn forward_with(
    changes: Option<&[usize]>,
    c_asp: f64,
    w: &[f64],
    active: &[bool],
    r: Rows<'_>,
    s: Sweep<'_>,
    windows: &mut Vec<(usize, usize)>,
) {
    let n = r.diag.len();
    let (diag, rhs, kc, kl) = (
        r.diag,
        &r.rhs[..n],
        &r.kc[..n],
        &r.kl[..n.saturating_sub(1)],
    );
    let (cp, inv, dprev, pf, qf) = (
        &mut s.cp[..n],
        &mut s.inv[..n],
        &mut s.dprev[..n],
        &mut s.pf[..n],
        &mut s.qf[..n],
    );
    let (w, active) = (&w[..n], &active[..n]);
    windows.clear();
    let mut e = Elim {
        n,
        c_asp,
        diag,
        rhs,
        kc,
        kl,
        w,
        active,
        cp,
        inv,
        dprev,
    };
    let Some(starts) = changes else {
        // Every row, without the windows' bookkeeping: the sweep every step
        // starts with, the same operations in the same order.
        let (mut i_prev, mut pf_prev, mut qf_prev, mut kl_prev) = (0.0, 0.0, 0.0, 0.0);
        let mut carry = n > 0 && e.dprev[0].is_nan();
        let mut j = 0;
        while j < n {
            // Four rows whose pivots all stand (nothing carried in, every
            // diagonal bitwise the last solve's: most rows of most steps)
            // take `Elim::pair`'s reuse branch twice without its tests:
            // the same operations on the right sides, so the same numbers.
            if !carry && j + 4 < n && e.four_stand(j) {
                for r in [j, j + 2] {
                    let [p0, q0, p1, q1] =
                        e.right_sides(r, kl_prev, e.inv[r], e.inv[r + 1], (pf_prev, qf_prev));
                    (pf[r], qf[r], pf[r + 1], qf[r + 1]) = (p0, q0, p1, q1);
                    (pf_prev, qf_prev) = (p1, q1);
                    kl_prev = kl[r + 1];
                }
                i_prev = e.inv[j + 3];
                j += 4;
                continue;
            }
            if j + 1 < n {
                let [p0, q0, p1, q1] =
                    e.pair(j, kl_prev, &mut i_prev, &mut carry, (pf_prev, qf_prev));
                (pf[j], qf[j], pf[j + 1], qf[j + 1]) = (p0, q0, p1, q1);
                (pf_prev, qf_prev) = (p1, q1);
                kl_prev = if j + 2 < n { kl[j + 1] } else { 0.0 };
                j += 2;
            } else {
                (pf_prev, qf_prev) = e.row(j, kl_prev, &mut i_prev, &mut carry, (pf_prev, qf_prev));
                pf[j] = pf_prev;
                qf[j] = qf_prev;
                j += 1;
            }
        }
        windows.push((0, n));
        return;
    };
    let mut next = 0;
    while next < starts.len() {
        // Rows are eliminated in pairs from an even row: a window starts
        // at its change's pair.
        let start = starts[next] & !1;
        let (mut i_prev, mut pf_prev, mut qf_prev, mut kl_prev) = if start == 0 {
            (0.0, 0.0, 0.0, 0.0)
        } else {
            (
                e.inv[start - 1],
                pf[start - 1],
                qf[start - 1],
                kl[start - 1],
            )
        };
        // Whether the pivot or the factor of the row above changed in this sweep.
        let mut carry = start == 0 && e.dprev[0].is_nan();
        let mut end = n;
        let mut j = start;
        while j < n {
            let rows = if j + 1 < n { 2 } else { 1 };
            let mut changed_here = false;
            while next < starts.len() && starts[next] < j + rows {
                changed_here = true;
                next += 1;
            }
            let same = |x: f64, y: f64| x.to_bits() == y.to_bits();
            if rows == 2 {
                let [p0, q0, p1, q1] =
                    e.pair(j, kl_prev, &mut i_prev, &mut carry, (pf_prev, qf_prev));
                if !changed_here
                    && !carry
                    && same(p0, pf[j])
                    && same(q0, qf[j])
                    && same(p1, pf[j + 1])
                    && same(q1, qf[j + 1])
                {
                    end = j;
                    break;
                }
                (pf[j], qf[j], pf[j + 1], qf[j + 1]) = (p0, q0, p1, q1);
                (pf_prev, qf_prev) = (p1, q1);
                kl_prev = if j + 2 < n { kl[j + 1] } else { 0.0 };
            } else {
                (pf_prev, qf_prev) = e.row(j, kl_prev, &mut i_prev, &mut carry, (pf_prev, qf_prev));
                if !changed_here && !carry && same(pf_prev, pf[j]) && same(qf_prev, qf[j]) {
                    end = j;
                    break;
                }
                pf[j] = pf_prev;
                qf[j] = qf_prev;
            }
            j += rows;
        }
        windows.push((start, end));
        if end == n {
            break;
        }
    }
}

/// The rows and pivots of [`forward`]'s elimination.
struct Elim<'a> {
    n: usize,
    c_asp: f64,
    diag: &'a [f64],
    rhs: &'a [f64],
    kc: &'a [f64],
    kl: &'a [f64],
    w: &'a [f64],
    active: &'a [bool],
    cp: &'a mut [f64],
    inv: &'a mut [f64],
    dprev: &'a mut [f64],
}

impl Elim<'_> {
    /// Row j's contact spring: `c_asp` where the road touches it, else 0.
    #[inline(always)]
    fn contact(&self, j: usize) -> f64 {
        if self.active[j] {
            self.c_asp
        } else {
            0.0
        }
    }

    /// Whether rows j..j + 4 have their diagonals bitwise as the last solve
    /// saw them (so, nothing carried in, their pivots stand).
    #[inline(always)]
    fn four_stand(&self, j: usize) -> bool {
        let mut same = true;
        for r in j..j + 4 {
            let cj = self.contact(r);
            same &= (self.diag[r] + cj).to_bits() == self.dprev[r].to_bits();
        }
        same
    }

    /// Rows j and j + 1 (j even, j + 1 < n) as [`Elim::row`] makes one,
    /// their pivots reused where both diagonals and the row above's pivot
    /// and factor are bitwise what the last solve saw. Where they are new,
    /// row j + 1's pivot inverse comes from row j - 1's in one step: with
    /// D_j = e_j - kl_(j-1)^2 i_(j-1) (e the diagonal with contact),
    /// i_(j+1) = D_j / (e_(j+1) e_j - kl_j^2 - e_(j+1) kl_(j-1)^2 i_(j-1)),
    /// two fused multiply-adds side by side and one division, so the
    /// pivots' dependency chain has one division per two rows (row j's
    /// 1 / D_j is divided alongside). `carry` is set when either row's
    /// pivot or factor changed. Returns the two rows' eliminated right
    /// sides ([`Elim::right_sides`]).
    #[inline(always)]
    fn pair(
        &mut self,
        j: usize,
        kl_prev: f64,
        i_prev: &mut f64,
        carry: &mut bool,
        (pf, qf): (f64, f64),
    ) -> [f64; 4] {
        let c0 = self.contact(j);
        let c1 = self.contact(j + 1);
        let (e0, e1) = (self.diag[j] + c0, self.diag[j + 1] + c1);
        let kl0 = self.kl[j];
        let (i0, i1) = if *carry
            || e0.to_bits() != self.dprev[j].to_bits()
            || e1.to_bits() != self.dprev[j + 1].to_bits()
        {
            let a = kl_prev * kl_prev;
            let d0 = (-a).mul_add(*i_prev, e0);
            let den = (-(e1 * a)).mul_add(*i_prev, e1.mul_add(e0, -(kl0 * kl0)));
            let (i0, i1) = (1.0 / d0, d0 / den);
            let f0 = -kl0 * i0;
            let f1 = if j + 2 < self.n {
                -self.kl[j + 1] * i1
            } else {
                0.0
            };
            *carry = f0.to_bits() != self.cp[j].to_bits()
                || i0.to_bits() != self.inv[j].to_bits()
                || f1.to_bits() != self.cp[j + 1].to_bits()
                || i1.to_bits() != self.inv[j + 1].to_bits();
            (self.cp[j], self.inv[j], self.dprev[j]) = (f0, i0, e0);
            (self.cp[j + 1], self.inv[j + 1], self.dprev[j + 1]) = (f1, i1, e1);
            (i0, i1)
        } else {
            *carry = false;
            (self.inv[j], self.inv[j + 1])
        };
        *i_prev = i1;
        self.right_sides(j, kl_prev, i0, i1, (pf, qf))
    }

    /// Rows j and j + 1's eliminated right sides from row j - 1's, with
    /// their pivot inverses: pf_j = b_j pf_(j-1) + t_j, b_j = kl_(j-1) i_j,
    /// t_j = (rhs_j + c_j w_j) i_j, and row j + 1's from row j - 1's too,
    /// (b_(j+1) b_j) pf_(j-1) + (b_(j+1) t_j + t_(j+1)), so each chain has
    /// one fused multiply-add per two rows (likewise qf with t_j = kc_j i_j).
    #[inline(always)]
    fn right_sides(
        &self,
        j: usize,
        kl_prev: f64,
        i0: f64,
        i1: f64,
        (pf, qf): (f64, f64),
    ) -> [f64; 4] {
        let c0 = self.contact(j);
        let c1 = self.contact(j + 1);
        let (b0, b1) = (kl_prev * i0, self.kl[j] * i1);
        let b = b1 * b0;
        let (t0, t1) = (
            (self.rhs[j] + c0 * self.w[j]) * i0,
            (self.rhs[j + 1] + c1 * self.w[j + 1]) * i1,
        );
        let (s0, s1) = (self.kc[j] * i0, self.kc[j + 1] * i1);
        [
            b0.mul_add(pf, t0),
            b0.mul_add(qf, s0),
            b.mul_add(pf, b1.mul_add(t0, t1)),
            b.mul_add(qf, b1.mul_add(s0, s1)),
        ]
    }

    /// Row j alone (the last row of an odd n): its pivot inverse (reused
    /// where its diagonal and the row above's pivot and factor are bitwise
    /// what the last solve saw; `carry`: one of those changed in this
    /// sweep; `i_prev`: the row above's, then this row's) and its two
    /// eliminated right sides from the row above's `(pf, qf)`.
    #[inline(always)]
    fn row(
        &mut self,
        j: usize,
        kl_prev: f64,
        i_prev: &mut f64,
        carry: &mut bool,
        (pf, qf): (f64, f64),
    ) -> (f64, f64) {
        let cj = self.contact(j);
        let d = self.diag[j] + cj;
        let i = if *carry || d.to_bits() != self.dprev[j].to_bits() {
            let i = 1.0 / (-(kl_prev * kl_prev)).mul_add(*i_prev, d);
            let c = if j + 1 < self.n { -self.kl[j] * i } else { 0.0 };
            *carry = c.to_bits() != self.cp[j].to_bits() || i.to_bits() != self.inv[j].to_bits();
            self.cp[j] = c;
            self.inv[j] = i;
            self.dprev[j] = d;
            i
        } else {
            *carry = false;
            self.inv[j]
        };
        *i_prev = i;
        // kl_prev i and the row's own term are off the dependency chains:
        // one fused multiply-add per row on each.
        let b = kl_prev * i;
        (
            b.mul_add(pf, (self.rhs[j] + cj * self.w[j]) * i),
            b.mul_add(qf, self.kc[j] * i),
        )
    }
}

/// Rows per block of the rim sums: a local re-solve recomputes only the
/// blocks it touched, and the total adds the blocks in a fixed order.
pub(super) const SUM_BLOCK: usize = 512;

/// The back substitution's state kept across solves: p, q and the rim sums
/// per block.
pub(super) struct Back<'a> {
    pub(super) p: &'a mut [f64],
    pub(super) q: &'a mut [f64],
    pub(super) kp: &'a mut [f64],
    pub(super) kq: &'a mut [f64],
    pub(super) dirty: &'a mut [bool],
}

/// Back substitution into p and q over the rows the forward `windows`
/// changed; returns (sum kc p, sum kc (q - 1)) for the rim equation.
///
/// Above a window's end nothing changed; below its start the forward
/// outputs are the old ones, so the substitution leaves the window at the
/// first such row that comes out bitwise as before and goes on at the next
/// window down. Only the sums of blocks it rewrote are recomputed.
#[inline(never)]
pub(super) fn backward(
    windows: &[(usize, usize)],
    kc: &[f64],
    cp: &[f64],
    pf: &[f64],
    qf: &[f64],
    b: Back<'_>,
) -> (f64, f64) {
    #[cfg(target_arch = "x86_64")]
    if super::passes::simd() {
        // SAFETY: AVX and FMA are present.
        return unsafe { backward_fma(windows, kc, cp, pf, qf, b) };
    }
    backward_with(windows, kc, cp, pf, qf, b)
}

/// [`backward`] compiled for AVX and FMA (the same numbers).
///
/// # Safety
/// The CPU must have AVX and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx,fma")]
unsafe fn backward_fma(
    windows: &[(usize, usize)],
    kc: &[f64],
    cp: &[f64],
    pf: &[f64],
    qf: &[f64],
    b: Back<'_>,
) -> (f64, f64) {
    backward_with(windows, kc, cp, pf, qf, b)
}

/// [`backward`]'s body: each pair of rows' p and q one fused multiply-add
/// on their dependency chains (`f64::mul_add`, one rounding everywhere),
/// and a block's rim sums in four partial sums, so neither sum is a chain
/// of dependent adds.
#[inline(always)]
fn backward_with(
    windows: &[(usize, usize)],
    kc: &[f64],
    cp: &[f64],
    pf: &[f64],
    qf: &[f64],
    b: Back<'_>,
) -> (f64, f64) {
    let n = kc.len();
    let (kc, cp, pf, qf, p, q) = (
        &kc[..n],
        &cp[..n],
        &pf[..n],
        &qf[..n],
        &mut b.p[..n],
        &mut b.q[..n],
    );
    // Rows go in pairs from an even row, as the forward sweep's: row
    // 2m + 1 from row 2m + 2 as in order, row 2m from row 2m + 2 too,
    // p_2m = cp_2m cp_(2m+1) p_(2m+2) + (pf_2m - cp_2m pf_(2m+1)), so each
    // chain has one fused multiply-add per two rows. The windows start at
    // even rows and end at even rows or n; with n odd, row n - 1 (whose
    // factor is 0) goes alone.
    let pair = |j: usize, pn: f64, qn: f64| {
        let (c0, c1) = (cp[j], cp[j + 1]);
        let c = c0 * c1;
        [
            c.mul_add(pn, (-c0).mul_add(pf[j + 1], pf[j])),
            c.mul_add(qn, (-c0).mul_add(qf[j + 1], qf[j])),
            (-c1).mul_add(pn, pf[j + 1]),
            (-c1).mul_add(qn, qf[j + 1]),
        ]
    };
    let mut wi = windows.len();
    while wi > 0 {
        wi -= 1;
        let (mut lo, hi) = windows[wi];
        debug_assert!(wi == 0 || windows[wi - 1].1 <= lo, "windows in order");
        debug_assert!(lo % 2 == 0 && (hi % 2 == 0 || hi == n), "windows at pairs");
        let (mut pn, mut qn) = if hi == n { (0.0, 0.0) } else { (p[hi], q[hi]) };
        let mut j = hi;
        if j % 2 == 1 && j > lo {
            // cp[n - 1] is 0: the last row needs no value above it.
            j -= 1;
            pn = (-cp[j]).mul_add(pn, pf[j]);
            qn = (-cp[j]).mul_add(qn, qf[j]);
            p[j] = pn;
            q[j] = qn;
        }
        // Inside the window every row is new (the windows are disjoint and
        // in order, so none below is met here): no compare, no merge.
        while j > lo {
            j -= 2;
            let [p0, q0, p1, q1] = pair(j, pn, qn);
            (p[j], q[j], p[j + 1], q[j + 1]) = (p0, q0, p1, q1);
            (pn, qn) = (p0, q0);
        }
        if lo < hi {
            b.dirty[lo / SUM_BLOCK..=(hi - 1) / SUM_BLOCK].fill(true);
        }
        while j > 0 {
            j -= 2;
            // Running into a lower window before settling: it merges.
            while wi > 0 && j < windows[wi - 1].1 {
                wi -= 1;
                lo = lo.min(windows[wi].0);
            }
            let [p0, q0, p1, q1] = pair(j, pn, qn);
            let same = |x: f64, y: f64| x.to_bits() == y.to_bits();
            if j < lo
                && same(p0, p[j])
                && same(q0, q[j])
                && same(p1, p[j + 1])
                && same(q1, q[j + 1])
            {
                break;
            }
            (p[j], q[j], p[j + 1], q[j + 1]) = (p0, q0, p1, q1);
            (pn, qn) = (p0, q0);
            // A pair never straddles a block (SUM_BLOCK is even).
            b.dirty[j / SUM_BLOCK] = true;
        }
    }
    for (blk, dirty) in b.dirty.iter_mut().enumerate() {
        if !*dirty {
            continue;
        }
        *dirty = false;
        let rows = blk * SUM_BLOCK..((blk + 1) * SUM_BLOCK).min(n);
        let (kc, p, q) = (&kc[rows.clone()], &p[rows.clone()], &q[rows]);
        let (mut sp, mut sq) = ([0.0f64; 4], [0.0f64; 4]);
        let (kc4, kc_rest) = kc.as_chunks::<4>();
        let (p4, p_rest) = p.as_chunks::<4>();
        let (q4, q_rest) = q.as_chunks::<4>();
        // The fours the AVX code summed (all of them), or none.
        let mut done = 0;
        #[cfg(target_arch = "x86_64")]
        if super::passes::simd() {
            // SAFETY: AVX is present.
            unsafe { rim_sums_avx(kc4, p4, q4, (&mut sp, &mut sq)) };
            done = kc4.len();
        }
        for ((k, p), q) in kc4[done..].iter().zip(&p4[done..]).zip(&q4[done..]) {
            for l in 0..4 {
                sp[l] += k[l] * p[l];
                sq[l] += k[l] * (q[l] - 1.0);
            }
        }
        for (l, ((k, p), q)) in kc_rest.iter().zip(p_rest).zip(q_rest).enumerate() {
            sp[l] += k * p;
            sq[l] += k * (q - 1.0);
        }
        b.kp[blk] = (sp[0] + sp[1]) + (sp[2] + sp[3]);
        b.kq[blk] = (sq[0] + sq[1]) + (sq[2] + sq[3]);
    }
    (b.kp.iter().sum(), b.kq.iter().sum())
}

/// The rim sums of one block's whole fours of rows (`kc p` and `kc (q -
/// 1)`, row j in lane j % 4) in AVX registers: each lane the portable
/// loop's operations in its order (no fused multiply-add), so the same
/// sums; the compiler made that loop two lanes wide.
///
/// # Safety
/// The CPU must have AVX.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn rim_sums_avx(
    kc: &[[f64; 4]],
    p: &[[f64; 4]],
    q: &[[f64; 4]],
    (sp, sq): (&mut [f64; 4], &mut [f64; 4]),
) {
    use std::arch::x86_64::*;
    // SAFETY: AVX is present (the caller's contract); every load is of one
    // array of four.
    unsafe {
        let (mut vp, mut vq) = (_mm256_loadu_pd(sp.as_ptr()), _mm256_loadu_pd(sq.as_ptr()));
        let one = _mm256_set1_pd(1.0);
        for ((k, p), q) in kc.iter().zip(p).zip(q) {
            let k = _mm256_loadu_pd(k.as_ptr());
            vp = _mm256_add_pd(vp, _mm256_mul_pd(k, _mm256_loadu_pd(p.as_ptr())));
            let qm = _mm256_sub_pd(_mm256_loadu_pd(q.as_ptr()), one);
            vq = _mm256_add_pd(vq, _mm256_mul_pd(k, qm));
        }
        _mm256_storeu_pd(sp.as_mut_ptr(), vp);
        _mm256_storeu_pd(sq.as_mut_ptr(), vq);
    }
}

#[cfg(test)]
mod tests;
