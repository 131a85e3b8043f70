//! The bordered tridiagonal solve of a step (MODEL.md 3): with the arms
//! eliminated, the node heights y = p + R q solve A p = b and A q = kc, A
//! tridiagonal in the nodes (columns, links, contact springs, mass), and the
//! rim R closes the load. Pure functions over slices; re-solves after a
//! contact change sweep only windows around the changes, and a step's first
//! sweep keeps q where its pivots stand while the stiffnesses do, bitwise
//! as a solve from scratch.

/// The rows of the bordered tridiagonal system that do not depend on contact.
pub(super) struct Rows<'a> {
    pub(super) diag: &'a [f64],
    pub(super) rhs: &'a [f64],
    pub(super) kc: &'a [f64],
    pub(super) kl: &'a [f64],
    /// Whether `kc` and `kl` are bitwise what the last solve saw (so are
    /// A q = kc's right side and off-diagonals): a full sweep then makes
    /// q anew only where the pivots changed, and as far as that carries.
    pub(super) stiffness_stands: bool,
}

/// The rows a sweep changed, as windows `[start, end)` in order, `start`
/// even and `end` even or n: those of p's elimination and those of q's
/// (the same but in a full sweep whose stiffnesses stood). Room for
/// every row, so a sweep never allocates.
#[derive(Debug, Clone, Default)]
pub(super) struct Windows {
    pub(super) p: Vec<(usize, usize)>,
    pub(super) q: Vec<(usize, usize)>,
}

impl Windows {
    /// Room for the windows of n rows.
    pub(super) fn with_capacity(n: usize) -> Windows {
        Windows {
            p: Vec::with_capacity(n),
            q: Vec::with_capacity(n),
        }
    }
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
/// one step per two rows: where the pivots are new, the pivots' chain is
/// one fused multiply-add and one division per pair (in the step the
/// sweep's other work and its eleven streams weigh more; README, the tenth
/// round). Compiled for AVX and FMA where the CPU has them, new pivots two
/// pairs at once ([`Elim::two_pairs_avx`]; `f64::mul_add` is one rounding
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
/// `windows` (the same for p and q). Without, every row is swept for p;
/// q's eliminated side too where the stiffnesses changed, else only from
/// a row whose pivot changed to the first pair whose qf comes out
/// bitwise as before (the rest stands): q's windows.
#[inline(never)]
pub(super) fn forward(
    changes: Option<&[usize]>,
    c_asp: f64,
    w: &[f64],
    active: &[bool],
    r: Rows<'_>,
    s: Sweep<'_>,
    windows: &mut Windows,
) {
    #[cfg(target_arch = "x86_64")]
    if super::passes::simd() {
        // SAFETY: AVX and FMA are present.
        return unsafe { forward_fma(changes, c_asp, w, active, r, s, windows) };
    }
    forward_with::<false>(changes, c_asp, w, active, r, s, windows)
}

/// [`forward`] compiled for AVX and FMA, where the pivots are new two
/// pairs to a register ([`Elim::two_pairs_avx`]; the same numbers).
///
/// # Safety
/// The CPU must have AVX and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx,fma")]
unsafe fn forward_fma(
    changes: Option<&[usize]>,
    c_asp: f64,
    w: &[f64],
    active: &[bool],
    r: Rows<'_>,
    s: Sweep<'_>,
    windows: &mut Windows,
) {
    forward_with::<true>(changes, c_asp, w, active, r, s, windows)
}

/// [`forward`]'s body; `AVX`: the caller has AVX and FMA (only
/// [`forward_fma`] passes true).
#[inline(always)]
fn forward_with<const AVX: bool>(
    changes: Option<&[usize]>,
    c_asp: f64,
    w: &[f64],
    active: &[bool],
    r: Rows<'_>,
    s: Sweep<'_>,
    windows: &mut Windows,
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
    let stands = r.stiffness_stands;
    windows.p.clear();
    windows.q.clear();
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
        windows.p.push((0, n));
        if stands {
            full_sweep::<true, AVX>(&mut e, pf, qf, &mut windows.q);
        } else {
            full_sweep::<false, AVX>(&mut e, pf, qf, &mut windows.q);
        }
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
        windows.p.push((start, end));
        if end == n {
            break;
        }
    }
    windows.q.extend_from_slice(&windows.p);
}

/// [`forward`] over every row (no window of the re-solves' kind): the sweep
/// every step starts with. `KEEP_Q` (the stiffnesses stand): where the
/// pivots stand and the row above's qf came out as before, qf is kept
/// (A q = kc has the same rows and right side there, so the same
/// solution), and the pairs whose qf or factors changed are left in `qwin`
/// as windows; without, every row's qf is made and `qwin` is every row.
/// The same operations on each value made, so the same numbers.
#[inline(always)]
fn full_sweep<const KEEP_Q: bool, const AVX: bool>(
    e: &mut Elim<'_>,
    pf: &mut [f64],
    qf: &mut [f64],
    qwin: &mut Vec<(usize, usize)>,
) {
    let n = e.n;
    let (mut i_prev, mut pf_prev, mut qf_prev, mut kl_prev) = (0.0, 0.0, 0.0, 0.0);
    let mut carry = n > 0 && e.dprev[0].is_nan();
    // KEEP_Q: whether the last row's qf changed (the next row's may too),
    // and the first row of the window of q's changes open, if any.
    let mut q_carry = false;
    let mut open: Option<usize> = None;
    let same = |x: f64, y: f64| x.to_bits() == y.to_bits();
    // Opens or closes q's window at pair (or lone row) j.
    let mut mark = |j: usize, changed: bool, open: &mut Option<usize>| {
        if changed {
            open.get_or_insert(j);
        } else if let Some(start) = open.take() {
            qwin.push((start, j));
        }
    };
    let mut j = 0;
    while j < n {
        // Four rows whose pivots all stand (nothing carried in, every
        // diagonal bitwise the last solve's: most rows of most steps)
        // take `Elim::pair`'s reuse branch twice without its tests: the
        // same operations on the right sides, so the same numbers.
        if !carry && j + 4 < n && e.four_stand(j) {
            if KEEP_Q && !q_carry {
                for r in [j, j + 2] {
                    let [p0, p1] = e.right_sides_p(r, kl_prev, e.inv[r], e.inv[r + 1], pf_prev);
                    (pf[r], pf[r + 1]) = (p0, p1);
                    pf_prev = p1;
                    kl_prev = e.kl[r + 1];
                }
                qf_prev = qf[j + 3];
                mark(j, false, &mut open);
            } else {
                for r in [j, j + 2] {
                    let [p0, q0, p1, q1] =
                        e.right_sides(r, kl_prev, e.inv[r], e.inv[r + 1], (pf_prev, qf_prev));
                    if KEEP_Q {
                        q_carry = !same(q1, qf[r + 1]);
                        mark(r, q_carry || !same(q0, qf[r]), &mut open);
                    }
                    (pf[r], qf[r], pf[r + 1], qf[r + 1]) = (p0, q0, p1, q1);
                    (pf_prev, qf_prev) = (p1, q1);
                    kl_prev = e.kl[r + 1];
                }
            }
            i_prev = e.inv[j + 3];
            j += 4;
            continue;
        }
        // Where the stiffnesses changed, nearly every row's pivot is new
        // (at 30 m/s, 95 % of such sweeps' fours of rows, the rest
        // standing): two pairs at once in AVX registers, the pivot chain
        // in scalar ones.
        #[cfg(target_arch = "x86_64")]
        if AVX && !KEEP_Q && j > 0 && j + 4 < n {
            let prev = (&mut i_prev, &mut pf_prev, &mut qf_prev);
            // SAFETY: AVX and FMA are present (only `forward_fma` passes
            // AVX); 0 < j and j + 4 < n.
            unsafe { e.two_pairs_avx(j, prev, &mut carry, pf, qf) };
            kl_prev = e.kl[j + 3];
            j += 4;
            continue;
        }
        if j + 1 < n {
            let [p0, q0, p1, q1] = e.pair(j, kl_prev, &mut i_prev, &mut carry, (pf_prev, qf_prev));
            if KEEP_Q {
                // `carry`: a pivot or factor of the pair changed.
                q_carry = !same(q1, qf[j + 1]);
                mark(j, carry || q_carry || !same(q0, qf[j]), &mut open);
            }
            (pf[j], qf[j], pf[j + 1], qf[j + 1]) = (p0, q0, p1, q1);
            (pf_prev, qf_prev) = (p1, q1);
            kl_prev = if j + 2 < n { e.kl[j + 1] } else { 0.0 };
            j += 2;
        } else {
            (pf_prev, qf_prev) = e.row(j, kl_prev, &mut i_prev, &mut carry, (pf_prev, qf_prev));
            if KEEP_Q {
                mark(j, carry || !same(qf_prev, qf[j]), &mut open);
            }
            pf[j] = pf_prev;
            qf[j] = qf_prev;
            j += 1;
        }
    }
    if !KEEP_Q {
        qwin.push((0, n));
    } else if let Some(start) = open {
        qwin.push((start, n));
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

    /// Rows j..j + 4 (0 < j, j + 4 < n) as two calls of [`Elim::pair`]
    /// make them, four rows to an AVX register: the diagonals, the
    /// factors, the compares with the last solve and the right sides;
    /// a pair's new pivots (its fused multiply-adds and division from the
    /// row above's pivot, the dependency chain) in scalar registers. The
    /// same operations on each value, and a pair's pivots made anew or
    /// reused where `pair` would (the second's when its diagonals changed
    /// or the first's pivots or factors did), so the same numbers. Writes
    /// the rows' pivots, factors, diagonals and eliminated right sides,
    /// and moves `prev` (the pivot inverse and pf, qf of the row above)
    /// and `carry` (the second pair's pivots or factors changed) on to
    /// row j + 3.
    ///
    /// # Safety
    /// The CPU must have AVX and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx,fma")]
    #[inline]
    unsafe fn two_pairs_avx(
        &mut self,
        j: usize,
        (i_prev, pf_prev, qf_prev): (&mut f64, &mut f64, &mut f64),
        carry: &mut bool,
        pf: &mut [f64],
        qf: &mut [f64],
    ) {
        use std::arch::x86_64::*;
        let n = self.n;
        let rows = [
            self.diag, self.rhs, self.kc, self.w, self.cp, self.inv, self.dprev,
        ];
        assert!(
            j > 0
                && j + 4 < n
                && rows.iter().chain([&*pf, &*qf].iter()).all(|a| a.len() == n)
                && self.active.len() == n
                && self.kl.len() + 1 == n,
            "rows j..j + 4 and links j - 1..j + 4 in range"
        );
        // SAFETY: AVX and FMA are present (the caller's contract); every
        // load and store is of four values at j..j + 4 <= n (links at
        // j - 1..j + 3 and j..j + 4 <= n - 1, four flags at j..j + 4), of
        // arrays of n (links n - 1) values, asserted above, unaligned; the
        // assembly reads and writes registers only.
        unsafe {
            let ld = |a: &[f64], k: usize| _mm256_loadu_pd(a.as_ptr().add(k));
            let bits = _mm256_castpd_si256;
            // Lanes 0 and 1 (the first pair), 2 and 3 (the second).
            let (first, second) = (
                _mm256_setr_epi64x(-1, -1, 0, 0),
                _mm256_setr_epi64x(0, 0, -1, -1),
            );
            // The contact springs: c_asp where the flag is set, else +0
            // (the portable code's `contact`).
            let flags = (self.active.as_ptr().add(j) as *const i32).read_unaligned();
            let on = _mm256_cvtepi32_pd(_mm_cvtepu8_epi32(_mm_cvtsi32_si128(flags)));
            let c = _mm256_and_pd(
                _mm256_cmp_pd::<_CMP_NEQ_UQ>(on, _mm256_setzero_pd()),
                _mm256_set1_pd(self.c_asp),
            );
            let e = _mm256_add_pd(ld(self.diag, j), c);
            // Which diagonals differ from the last solve's, bit for bit.
            let moved = bits(_mm256_xor_pd(e, ld(self.dprev, j)));
            let mut ev = [0.0; 4];
            _mm256_storeu_pd(ev.as_mut_ptr(), e);
            // [kl_(j-1), kl_j, kl_(j+1), kl_(j+2)]: the pairs' links above
            // and inside, as `pair` takes them.
            let links = ld(self.kl, j - 1);
            let mut kv = [0.0; 4];
            _mm256_storeu_pd(kv.as_mut_ptr(), links);
            // `pair`'s new pivot inverses: d0 = e0 - a i_prev and den, a =
            // kl_prev^2, as vfnmadd (-(x y) + z, one rounding:
            // (-x).mul_add(y, z)), then 1 / d0 and d0 / den. The chain's
            // part in assembly, which the compiler cannot gather into a
            // vector register (it did so with these operations written in
            // Rust, putting shuffles and the other lanes' wait on the
            // chain).
            let pivots = |i_prev: f64, e0: f64, e1: f64, above: f64, inside: f64| {
                let a = above * above;
                let (e1a, c1) = (e1 * a, e1.mul_add(e0, -(inside * inside)));
                let (d0, i1): (f64, f64);
                std::arch::asm!(
                    "vfnmadd213sd {d0}, {ip}, {e0}",
                    "vfnmadd213sd {dn}, {ip}, {c1}",
                    "vdivsd {dn}, {d0}, {dn}",
                    d0 = inout(xmm_reg) a => d0,
                    dn = inout(xmm_reg) e1a => i1,
                    ip = in(xmm_reg) i_prev,
                    e0 = in(xmm_reg) e0,
                    c1 = in(xmm_reg) c1,
                    options(pure, nomem, nostack),
                );
                (1.0 / d0, i1)
            };
            let inv_old = ld(self.inv, j);
            let new_first = *carry || _mm256_testz_si256(moved, first) == 0;
            let (i0, i1) = if new_first {
                pivots(*i_prev, ev[0], ev[1], kv[0], kv[1])
            } else {
                (self.inv[j], self.inv[j + 1])
            };
            // The first pair's pivots or factors changed (`pair`'s carry),
            // asked only where the second's diagonals stand.
            let first_changed = || {
                let f = [-self.kl[j] * i0, -self.kl[j + 1] * i1];
                new_first
                    && (f[0].to_bits() != self.cp[j].to_bits()
                        || i0.to_bits() != self.inv[j].to_bits()
                        || f[1].to_bits() != self.cp[j + 1].to_bits()
                        || i1.to_bits() != self.inv[j + 1].to_bits())
            };
            let new_second = _mm256_testz_si256(moved, second) == 0 || first_changed();
            let (i2, i3) = if new_second {
                pivots(i1, ev[2], ev[3], kv[2], kv[3])
            } else {
                (self.inv[j + 2], self.inv[j + 3])
            };
            *i_prev = i3;
            let inv = _mm256_setr_pd(i0, i1, i2, i3);
            let f = _mm256_mul_pd(_mm256_xor_pd(ld(self.kl, j), _mm256_set1_pd(-0.0)), inv);
            let cp_old = ld(self.cp, j);
            let changed = bits(_mm256_or_pd(
                _mm256_xor_pd(f, cp_old),
                _mm256_xor_pd(inv, inv_old),
            ));
            *carry = new_second && _mm256_testz_si256(changed, second) == 0;
            // A reused pair keeps its factors (and its pivots and
            // diagonals, which `inv` and `e` hold bitwise).
            let made = |p: bool| if p { -1 } else { 0 };
            let (m0, m1) = (made(new_first), made(new_second));
            let keep = _mm256_castsi256_pd(_mm256_setr_epi64x(m0, m0, m1, m1));
            _mm256_storeu_pd(
                self.cp.as_mut_ptr().add(j),
                _mm256_blendv_pd(cp_old, f, keep),
            );
            _mm256_storeu_pd(self.inv.as_mut_ptr().add(j), inv);
            _mm256_storeu_pd(self.dprev.as_mut_ptr().add(j), e);
            // `right_sides` of both pairs: b = kl_prev i per row, t and s
            // (p's and q's own terms), then per pair [p0, q0, p1, q1] =
            // [b0, b0, b1 b0, b1 b0] (pf, qf above) + [t0, s0, b1 t0 + t1,
            // b1 s0 + s1], one fused multiply-add on the chain.
            let b = _mm256_mul_pd(links, inv);
            let t = _mm256_mul_pd(
                _mm256_add_pd(ld(self.rhs, j), _mm256_mul_pd(c, ld(self.w, j))),
                inv,
            );
            let s = _mm256_mul_pd(ld(self.kc, j), inv);
            let (own0, own1) = (_mm256_unpacklo_pd(t, s), _mm256_unpackhi_pd(t, s));
            let (b0, b1) = (
                _mm256_permute_pd::<0b0000>(b),
                _mm256_permute_pd::<0b1111>(b),
            );
            let carried = _mm256_fmadd_pd(b1, own0, own1);
            let bb = _mm256_mul_pd(b1, b0);
            let above = _mm256_setr_pd(*pf_prev, *qf_prev, *pf_prev, *qf_prev);
            let out0 = _mm256_fmadd_pd(
                _mm256_permute2f128_pd::<0x20>(b0, bb),
                above,
                _mm256_permute2f128_pd::<0x20>(own0, carried),
            );
            let out1 = _mm256_fmadd_pd(
                _mm256_permute2f128_pd::<0x31>(b0, bb),
                _mm256_permute2f128_pd::<0x11>(out0, out0),
                _mm256_permute2f128_pd::<0x31>(own0, carried),
            );
            let (x, y) = (
                _mm256_permute2f128_pd::<0x20>(out0, out1),
                _mm256_permute2f128_pd::<0x31>(out0, out1),
            );
            _mm256_storeu_pd(pf.as_mut_ptr().add(j), _mm256_unpacklo_pd(x, y));
            _mm256_storeu_pd(qf.as_mut_ptr().add(j), _mm256_unpackhi_pd(x, y));
            let mut last = [0.0; 4];
            _mm256_storeu_pd(last.as_mut_ptr(), out1);
            (*pf_prev, *qf_prev) = (last[2], last[3]);
        }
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
        let [p0, p1] = self.right_sides_p(j, kl_prev, i0, i1, pf);
        let (b0, b1, b) = self.multipliers(j, kl_prev, i0, i1);
        let (s0, s1) = (self.kc[j] * i0, self.kc[j + 1] * i1);
        [
            p0,
            b0.mul_add(qf, s0),
            p1,
            b.mul_add(qf, b1.mul_add(s0, s1)),
        ]
    }

    /// [`Elim::right_sides`]' p half: rows j and j + 1's pf from row j -
    /// 1's.
    #[inline(always)]
    fn right_sides_p(&self, j: usize, kl_prev: f64, i0: f64, i1: f64, pf: f64) -> [f64; 2] {
        let (b0, b1, b) = self.multipliers(j, kl_prev, i0, i1);
        let c0 = self.contact(j);
        let c1 = self.contact(j + 1);
        let (t0, t1) = (
            (self.rhs[j] + c0 * self.w[j]) * i0,
            (self.rhs[j + 1] + c1 * self.w[j + 1]) * i1,
        );
        [b0.mul_add(pf, t0), b.mul_add(pf, b1.mul_add(t0, t1))]
    }

    /// Rows j and j + 1's multipliers of the row above's eliminated sides,
    /// b_j = kl_(j-1) i_j and b_(j+1) = kl_j i_(j+1), and their product
    /// (what carries row j - 1's to row j + 1).
    #[inline(always)]
    fn multipliers(&self, j: usize, kl_prev: f64, i0: f64, i1: f64) -> (f64, f64, f64) {
        let (b0, b1) = (kl_prev * i0, self.kl[j] * i1);
        (b0, b1, b1 * b0)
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
/// per block, with the blocks whose p or q changed.
pub(super) struct Back<'a> {
    pub(super) p: &'a mut [f64],
    pub(super) q: &'a mut [f64],
    pub(super) kp: &'a mut [f64],
    pub(super) kq: &'a mut [f64],
    pub(super) dirty_p: &'a mut [bool],
    pub(super) dirty_q: &'a mut [bool],
}

/// Back substitution into p and q over the rows the forward `windows`
/// changed (each its own); returns (sum kc p, sum kc (q - 1)) for the rim
/// equation.
///
/// Above a window's end nothing changed; below its start the forward
/// outputs are the old ones, so the substitution leaves the window at the
/// first such row that comes out bitwise as before and goes on at the next
/// window down. Only the sums of blocks it rewrote are recomputed (kc is
/// the last solve's wherever q's windows leave a block alone).
#[inline(never)]
pub(super) fn backward(
    windows: &Windows,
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
    windows: &Windows,
    kc: &[f64],
    cp: &[f64],
    pf: &[f64],
    qf: &[f64],
    b: Back<'_>,
) -> (f64, f64) {
    backward_with(windows, kc, cp, pf, qf, b)
}

/// [`backward`]'s body: p and q in one substitution where their windows
/// are the same (a re-solve, or a sweep that made every qf), else each in
/// its own; a block's rim sums in four partial sums, so neither sum is a
/// chain of dependent adds.
#[inline(always)]
fn backward_with(
    windows: &Windows,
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
    if windows.p == windows.q {
        substitute(&windows.p, cp, [pf, qf], [p, q], [b.dirty_p, b.dirty_q]);
    } else {
        substitute(&windows.p, cp, [pf], [p], [b.dirty_p]);
        substitute(&windows.q, cp, [qf], [q], [b.dirty_q]);
    }
    for blk in 0..b.kp.len() {
        let rows = blk * SUM_BLOCK..((blk + 1) * SUM_BLOCK).min(n);
        let (kc, p, q) = (&kc[rows.clone()], &p[rows.clone()], &q[rows]);
        match (
            std::mem::take(&mut b.dirty_p[blk]),
            std::mem::take(&mut b.dirty_q[blk]),
        ) {
            (true, true) => [b.kp[blk], b.kq[blk]] = rim_sums(kc, [p, q], [0.0, 1.0]),
            (true, false) => [b.kp[blk]] = rim_sums(kc, [p], [0.0]),
            (false, true) => [b.kq[blk]] = rim_sums(kc, [q], [1.0]),
            (false, false) => {}
        }
    }
    (b.kp.iter().sum(), b.kq.iter().sum())
}

/// The substitution of `K` unknowns (p, q or both) over their `windows`,
/// marking the sum blocks each rewrote in its `dirty`: each pair of rows'
/// values one fused multiply-add on their dependency chains
/// (`f64::mul_add`, one rounding everywhere), the same operations for each
/// unknown whether it goes alone or with the other.
#[inline(always)]
fn substitute<const K: usize>(
    windows: &[(usize, usize)],
    cp: &[f64],
    xf: [&[f64]; K],
    x: [&mut [f64]; K],
    dirty: [&mut [bool]; K],
) {
    let n = cp.len();
    let mut dirty = dirty;
    // Rows go in pairs from an even row, as the forward sweep's: row
    // 2m + 1 from row 2m + 2 as in order, row 2m from row 2m + 2 too,
    // p_2m = cp_2m cp_(2m+1) p_(2m+2) + (pf_2m - cp_2m pf_(2m+1)), so each
    // chain has one fused multiply-add per two rows. The windows start at
    // even rows and end at even rows or n; with n odd, row n - 1 (whose
    // factor is 0) goes alone.
    let pair = |j: usize, xn: [f64; K]| {
        let (c0, c1) = (cp[j], cp[j + 1]);
        let c = c0 * c1;
        let x0: [f64; K] =
            std::array::from_fn(|k| c.mul_add(xn[k], (-c0).mul_add(xf[k][j + 1], xf[k][j])));
        let x1: [f64; K] = std::array::from_fn(|k| (-c1).mul_add(xn[k], xf[k][j + 1]));
        (x0, x1)
    };
    let mut wi = windows.len();
    while wi > 0 {
        wi -= 1;
        let (mut lo, hi) = windows[wi];
        debug_assert!(wi == 0 || windows[wi - 1].1 <= lo, "windows in order");
        debug_assert!(lo % 2 == 0 && (hi % 2 == 0 || hi == n), "windows at pairs");
        let mut xn: [f64; K] = std::array::from_fn(|k| if hi == n { 0.0 } else { x[k][hi] });
        let mut j = hi;
        if j % 2 == 1 && j > lo {
            // cp[n - 1] is 0: the last row needs no value above it.
            j -= 1;
            for k in 0..K {
                xn[k] = (-cp[j]).mul_add(xn[k], xf[k][j]);
                x[k][j] = xn[k];
            }
        }
        // Inside the window every row is new (the windows are disjoint and
        // in order, so none below is met here): no compare, no merge.
        while j > lo {
            j -= 2;
            let (x0, x1) = pair(j, xn);
            for k in 0..K {
                (x[k][j], x[k][j + 1]) = (x0[k], x1[k]);
            }
            xn = x0;
        }
        if lo < hi {
            for d in &mut dirty {
                d[lo / SUM_BLOCK..=(hi - 1) / SUM_BLOCK].fill(true);
            }
        }
        while j > 0 {
            j -= 2;
            // Running into a lower window before settling: it merges.
            while wi > 0 && j < windows[wi - 1].1 {
                wi -= 1;
                lo = lo.min(windows[wi].0);
            }
            let (x0, x1) = pair(j, xn);
            let same = |a: f64, b: f64| a.to_bits() == b.to_bits();
            if j < lo && (0..K).all(|k| same(x0[k], x[k][j]) && same(x1[k], x[k][j + 1])) {
                break;
            }
            for k in 0..K {
                (x[k][j], x[k][j + 1]) = (x0[k], x1[k]);
                // A pair never straddles a block (SUM_BLOCK is even).
                dirty[k][j / SUM_BLOCK] = true;
            }
            xn = x0;
        }
    }
}

/// One block's rim sums `sum kc (x - shift)` of `K` unknowns (`kc p` with
/// shift 0, `kc (q - 1)` with shift 1) in one pass over kc, row j in
/// partial sum j % 4, the lanes added in a fixed order.
#[inline(always)]
fn rim_sums<const K: usize>(kc: &[f64], x: [&[f64]; K], shift: [f64; K]) -> [f64; K] {
    let mut s = [[0.0f64; 4]; K];
    let (kc4, kc_rest) = kc.as_chunks::<4>();
    // The fours the AVX code summed (all of them), or none.
    let mut done = 0;
    #[cfg(target_arch = "x86_64")]
    if super::passes::simd() {
        // SAFETY: AVX is present.
        unsafe { rim_sums_avx(kc4, x, shift, &mut s) };
        done = kc4.len();
    }
    for (r, k) in kc4.iter().enumerate().skip(done) {
        for i in 0..K {
            for l in 0..4 {
                s[i][l] += k[l] * (x[i][4 * r + l] - shift[i]);
            }
        }
    }
    let whole = 4 * kc4.len();
    for (l, k) in kc_rest.iter().enumerate() {
        for i in 0..K {
            s[i][l] += k * (x[i][whole + l] - shift[i]);
        }
    }
    std::array::from_fn(|i| (s[i][0] + s[i][1]) + (s[i][2] + s[i][3]))
}

/// [`rim_sums`]' whole fours of rows in AVX registers: each lane the
/// portable loop's operations in its order (no fused multiply-add), so the
/// same sums; the compiler made that loop two lanes wide.
///
/// # Safety
/// The CPU must have AVX; each `x` at least as long as `kc`'s rows.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
unsafe fn rim_sums_avx<const K: usize>(
    kc: &[[f64; 4]],
    x: [&[f64]; K],
    shift: [f64; K],
    s: &mut [[f64; 4]; K],
) {
    use std::arch::x86_64::*;
    assert!(x.iter().all(|x| x.len() >= 4 * kc.len()));
    // SAFETY: AVX is present (the caller's contract); every load is of
    // four values at 4 r..4 r + 4 <= 4 kc.len() <= x.len() (asserted).
    unsafe {
        let mut acc: [__m256d; K] = std::array::from_fn(|i| _mm256_loadu_pd(s[i].as_ptr()));
        let vs: [__m256d; K] = std::array::from_fn(|i| _mm256_set1_pd(shift[i]));
        for (r, k) in kc.iter().enumerate() {
            let k = _mm256_loadu_pd(k.as_ptr());
            for i in 0..K {
                let d = _mm256_sub_pd(_mm256_loadu_pd(x[i].as_ptr().add(4 * r)), vs[i]);
                acc[i] = _mm256_add_pd(acc[i], _mm256_mul_pd(k, d));
            }
        }
        for i in 0..K {
            _mm256_storeu_pd(s[i].as_mut_ptr(), acc[i]);
        }
    }
}

#[cfg(test)]
mod tests;
