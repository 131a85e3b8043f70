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
/// 1 / (d_j - kl_(j-1)^2 i_(j-1)), one fused multiply-add and the division
/// on the rows' dependency chain (the square is off it): the sweep is
/// bound by that chain's latency where the pivots are new. Compiled for
/// FMA where the CPU has it (`f64::mul_add` is one rounding everywhere,
/// so the numbers do not depend on it).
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
/// changed row and ends at the first row past the changes it met whose
/// outputs come out bitwise as before (every later row would too, up to
/// the next change). The windows swept, `[start, end)` with `end` the
/// matching row or n, are left in `windows`. Without, every row is swept.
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
            // take `Elim::row`'s reuse branch without its per-row tests:
            // the same operations on the right sides, so the same numbers.
            if !carry && j + 4 < n && e.four_stand(j) {
                for r in j..j + 4 {
                    let i = e.inv[r];
                    let cj = if active[r] { c_asp } else { 0.0 };
                    let b = kl_prev * i;
                    pf_prev = b.mul_add(pf_prev, (rhs[r] + cj * w[r]) * i);
                    qf_prev = b.mul_add(qf_prev, kc[r] * i);
                    pf[r] = pf_prev;
                    qf[r] = qf_prev;
                    kl_prev = kl[r];
                }
                i_prev = e.inv[j + 3];
                j += 4;
                continue;
            }
            (pf_prev, qf_prev) = e.row(j, kl_prev, &mut i_prev, &mut carry, (pf_prev, qf_prev));
            pf[j] = pf_prev;
            qf[j] = qf_prev;
            kl_prev = if j + 1 < n { kl[j] } else { 0.0 };
            j += 1;
        }
        windows.push((0, n));
        return;
    };
    let mut next = 0;
    while next < starts.len() {
        let start = starts[next];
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
        for j in start..n {
            while next < starts.len() && starts[next] <= j {
                next += 1;
            }
            (pf_prev, qf_prev) = e.row(j, kl_prev, &mut i_prev, &mut carry, (pf_prev, qf_prev));
            let changed_here = starts.get(next.wrapping_sub(1)) == Some(&j);
            if !changed_here
                && !carry
                && pf_prev.to_bits() == pf[j].to_bits()
                && qf_prev.to_bits() == qf[j].to_bits()
            {
                end = j;
                break;
            }
            pf[j] = pf_prev;
            qf[j] = qf_prev;
            kl_prev = if j + 1 < n { kl[j] } else { 0.0 };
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
    /// Whether rows j..j + 4 have their diagonals bitwise as the last solve
    /// saw them (so, nothing carried in, their pivots stand).
    #[inline(always)]
    fn four_stand(&self, j: usize) -> bool {
        let mut same = true;
        for r in j..j + 4 {
            let cj = if self.active[r] { self.c_asp } else { 0.0 };
            same &= (self.diag[r] + cj).to_bits() == self.dprev[r].to_bits();
        }
        same
    }

    /// Row j's pivot inverse (reused where its diagonal and the row above's
    /// pivot and factor are bitwise what the last solve saw; `carry`: one
    /// of those changed in this sweep; `i_prev`: the row above's, then
    /// this row's) and its two eliminated right sides from the row above's
    /// `(pf, qf)`.
    #[inline(always)]
    fn row(
        &mut self,
        j: usize,
        kl_prev: f64,
        i_prev: &mut f64,
        carry: &mut bool,
        (pf, qf): (f64, f64),
    ) -> (f64, f64) {
        let cj = if self.active[j] { self.c_asp } else { 0.0 };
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

/// [`backward`]'s body: each row's p and q one fused multiply-add on
/// their dependency chains (`f64::mul_add`, one rounding everywhere), and
/// a block's rim sums in four partial sums, so neither sum is a chain of
/// dependent adds.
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
    let mut wi = windows.len();
    while wi > 0 {
        wi -= 1;
        let (mut lo, hi) = windows[wi];
        debug_assert!(wi == 0 || windows[wi - 1].1 <= lo, "windows in order");
        // cp[n - 1] is 0: the last row needs no value above it.
        let (mut pn, mut qn) = if hi == n { (0.0, 0.0) } else { (p[hi], q[hi]) };
        // Inside the window every row is new (the windows are disjoint and
        // in order, so none below is met here): no compare, no merge.
        for j in (lo..hi).rev() {
            pn = (-cp[j]).mul_add(pn, pf[j]);
            qn = (-cp[j]).mul_add(qn, qf[j]);
            p[j] = pn;
            q[j] = qn;
        }
        if lo < hi {
            b.dirty[lo / SUM_BLOCK..=(hi - 1) / SUM_BLOCK].fill(true);
        }
        let mut j = lo;
        while j > 0 {
            j -= 1;
            // Running into a lower window before settling: it merges.
            while wi > 0 && j < windows[wi - 1].1 {
                wi -= 1;
                lo = lo.min(windows[wi].0);
            }
            let pj = (-cp[j]).mul_add(pn, pf[j]);
            let qj = (-cp[j]).mul_add(qn, qf[j]);
            if j < lo && pj.to_bits() == p[j].to_bits() && qj.to_bits() == q[j].to_bits() {
                break;
            }
            pn = pj;
            qn = qj;
            p[j] = pn;
            q[j] = qn;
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
        for ((k, p), q) in kc4.iter().zip(p4).zip(q4) {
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

#[cfg(test)]
mod tests;
