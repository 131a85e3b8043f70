use super::*;
use crate::texture::synth::SplitMix64;

/// A random system of the step's shape: diagonal kc + links + extra, links
/// kl > 0, some rows in contact.
struct System {
    diag: Vec<f64>,
    rhs: Vec<f64>,
    kc: Vec<f64>,
    kl: Vec<f64>,
    w: Vec<f64>,
    active: Vec<bool>,
}

const C_ASP: f64 = 3.0e4;

fn system(n: usize, seed: u64) -> System {
    let mut rng = SplitMix64::new(seed);
    let kc: Vec<f64> = (0..n).map(|_| 1.0 + rng.next_f64()).collect();
    let kl: Vec<f64> = (0..n - 1).map(|_| 10.0 * rng.next_f64()).collect();
    let diag = (0..n)
        .map(|j| {
            let left = if j > 0 { kl[j - 1] } else { 0.0 };
            let right = if j + 1 < n { kl[j] } else { 0.0 };
            kc[j] + left + right + rng.next_f64()
        })
        .collect();
    System {
        diag,
        rhs: (0..n).map(|_| rng.next_f64() - 0.5).collect(),
        kc,
        kl,
        w: (0..n).map(|_| rng.next_f64() * 1e-3).collect(),
        active: (0..n).map(|_| rng.next_f64() < 0.3).collect(),
    }
}

/// The solver's outputs kept across solves.
struct Solver {
    cp: Vec<f64>,
    inv: Vec<f64>,
    dprev: Vec<f64>,
    pf: Vec<f64>,
    qf: Vec<f64>,
    p: Vec<f64>,
    q: Vec<f64>,
    kp: Vec<f64>,
    kq: Vec<f64>,
    dirty_p: Vec<bool>,
    dirty_q: Vec<bool>,
    windows: Windows,
}

impl Solver {
    fn new(n: usize) -> Solver {
        let blocks = n.div_ceil(SUM_BLOCK);
        Solver {
            cp: vec![0.0; n],
            inv: vec![0.0; n],
            dprev: vec![f64::NAN; n],
            pf: vec![0.0; n],
            qf: vec![0.0; n],
            p: vec![0.0; n],
            q: vec![0.0; n],
            kp: vec![0.0; blocks],
            kq: vec![0.0; blocks],
            dirty_p: vec![false; blocks],
            dirty_q: vec![false; blocks],
            windows: Windows::default(),
        }
    }

    /// A solve of `sys` whose kc and kl are those of the last solve
    /// (`stands`) or not.
    fn solve_with(&mut self, sys: &System, changes: Option<&[usize]>, stands: bool) -> (f64, f64) {
        forward(
            changes,
            C_ASP,
            &sys.w,
            &sys.active,
            Rows {
                diag: &sys.diag,
                rhs: &sys.rhs,
                kc: &sys.kc,
                kl: &sys.kl,
                stiffness_stands: stands,
            },
            Sweep {
                cp: &mut self.cp,
                inv: &mut self.inv,
                dprev: &mut self.dprev,
                pf: &mut self.pf,
                qf: &mut self.qf,
            },
            &mut self.windows,
        );
        backward(
            &self.windows,
            &sys.kc,
            &self.cp,
            &self.pf,
            &self.qf,
            Back {
                p: &mut self.p,
                q: &mut self.q,
                kp: &mut self.kp,
                kq: &mut self.kq,
                dirty_p: &mut self.dirty_p,
                dirty_q: &mut self.dirty_q,
            },
        )
    }

    /// A solve of `sys` with nothing assumed of its stiffnesses (every
    /// qf made).
    fn solve(&mut self, sys: &System, changes: Option<&[usize]>) -> (f64, f64) {
        self.solve_with(sys, changes, false)
    }
}

/// A x for the tridiagonal A of `sys`: diagonal diag + c_asp on contact
/// rows, off-diagonals -kl.
fn apply(sys: &System, x: &[f64]) -> Vec<f64> {
    let n = x.len();
    (0..n)
        .map(|j| {
            let d = sys.diag[j] + if sys.active[j] { C_ASP } else { 0.0 };
            let mut r = d * x[j];
            if j > 0 {
                r -= sys.kl[j - 1] * x[j - 1];
            }
            if j + 1 < n {
                r -= sys.kl[j] * x[j + 1];
            }
            r
        })
        .collect()
}

/// The sweeps solve A p = b + c_asp w (contact rows) and A q = kc: the
/// residuals are at rounding level, and the rim sums are sum kc p and
/// sum kc (q - 1).
#[test]
fn sweeps_solve_the_tridiagonal_systems() {
    let n = 3 * SUM_BLOCK + 17;
    let sys = system(n, 7);
    let mut s = Solver::new(n);
    let (kp, kq) = s.solve(&sys, None);
    let ap = apply(&sys, &s.p);
    let aq = apply(&sys, &s.q);
    for j in 0..n {
        let b = sys.rhs[j] + if sys.active[j] { C_ASP * sys.w[j] } else { 0.0 };
        assert!((ap[j] - b).abs() <= 1e-12 * (1.0 + b.abs()), "p row {j}");
        assert!((aq[j] - sys.kc[j]).abs() <= 1e-12 * sys.kc[j], "q row {j}");
    }
    let want_kp: f64 = (0..n).map(|j| sys.kc[j] * s.p[j]).sum();
    let want_kq: f64 = (0..n).map(|j| sys.kc[j] * (s.q[j] - 1.0)).sum();
    assert!((kp - want_kp).abs() <= 1e-12 * want_kp.abs().max(1.0));
    assert!((kq - want_kq).abs() <= 1e-12 * want_kq.abs().max(1.0));
}

/// The sweeps solve a long chain with the step's stiffnesses (diagonals
/// near 1e9 N/m, links near 4e8) to rounding level: the pivots' recurrence
/// neither loses accuracy nor leaves f64's range (the leading minors it
/// stands for would, within 35 rows).
#[test]
fn sweeps_solve_a_long_stiff_chain() {
    let n = 30_000;
    let mut sys = system(n, 5);
    for v in sys
        .kc
        .iter_mut()
        .chain(sys.kl.iter_mut())
        .chain(sys.diag.iter_mut())
    {
        *v *= 4e7;
    }
    let mut s = Solver::new(n);
    s.solve(&sys, None);
    let (ap, aq) = (apply(&sys, &s.p), apply(&sys, &s.q));
    for j in 0..n {
        let b = sys.rhs[j] + if sys.active[j] { C_ASP * sys.w[j] } else { 0.0 };
        let scale = sys.diag[j] * (s.p[j].abs() + 1e-30);
        assert!((ap[j] - b).abs() <= 1e-12 * (scale + b.abs()), "p row {j}");
        assert!((aq[j] - sys.kc[j]).abs() <= 1e-12 * sys.kc[j], "q row {j}");
    }
    assert!(s.p.iter().chain(&s.q).all(|x| x.is_finite()));
}

/// After contact flips at a few rows, the windowed re-solve gives bitwise
/// what a solve from scratch of the new system gives, and sweeps fewer rows.
#[test]
fn windowed_resolves_equal_a_solve_from_scratch() {
    let n = 4 * SUM_BLOCK;
    let mut sys = system(n, 11);
    let mut s = Solver::new(n);
    s.solve(&sys, None);
    let mut rng = SplitMix64::new(3);
    for round in 0..20 {
        let mut changes: Vec<usize> = (0..1 + round % 4)
            .map(|_| (rng.next_f64() * n as f64) as usize % n)
            .collect();
        changes.sort_unstable();
        changes.dedup();
        for &j in &changes {
            sys.active[j] = !sys.active[j];
        }
        let sums = s.solve(&sys, Some(&changes));
        let swept: usize = s.windows.p.iter().map(|(a, b)| b - a).sum();
        assert!(swept < n, "round {round}: the re-solve swept every row");
        let mut fresh = Solver::new(n);
        let fresh_sums = fresh.solve(&sys, None);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&s.p), bits(&fresh.p), "p, round {round}");
        assert_eq!(bits(&s.q), bits(&fresh.q), "q, round {round}");
        assert_eq!(
            (sums.0.to_bits(), sums.1.to_bits()),
            (fresh_sums.0.to_bits(), fresh_sums.1.to_bits()),
            "sums, round {round}"
        );
    }
}

/// Rows go in pairs from an even row: windows that start at an odd row,
/// at the first or last row, at both rows of a pair, or at the lone last
/// row of an odd chain re-solve bitwise as a solve from scratch, in
/// chains of even and odd length.
#[test]
fn windows_at_pairs_and_ends_equal_a_solve_from_scratch() {
    for n in [2, 3, 8, 9, 2 * SUM_BLOCK, 2 * SUM_BLOCK + 1] {
        let mut sys = system(n, 13);
        let mut s = Solver::new(n);
        s.solve(&sys, None);
        let mid = (n / 2) | 1;
        for changes in [
            vec![0],
            vec![n - 1],
            vec![n - 2, n - 1],
            vec![1.min(n - 1)],
            vec![mid.min(n - 1)],
            vec![0, mid.min(n - 1), n - 1],
        ] {
            let mut changes = changes;
            changes.dedup();
            for &j in &changes {
                sys.active[j] = !sys.active[j];
            }
            let sums = s.solve(&sys, Some(&changes));
            let mut fresh = Solver::new(n);
            let fresh_sums = fresh.solve(&sys, None);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            let what = format!("n {n}, changes {changes:?}");
            assert!(
                s.windows
                    .p
                    .iter()
                    .all(|&(a, b)| a % 2 == 0 && (b % 2 == 0 || b == n)),
                "{what}: windows {:?}",
                s.windows
            );
            assert_eq!(bits(&s.p), bits(&fresh.p), "{what}: p");
            assert_eq!(bits(&s.q), bits(&fresh.q), "{what}: q");
            assert_eq!(bits(&s.inv), bits(&fresh.inv), "{what}: pivots");
            assert_eq!(
                (sums.0.to_bits(), sums.1.to_bits()),
                (fresh_sums.0.to_bits(), fresh_sums.1.to_bits()),
                "{what}: sums"
            );
        }
    }
}

/// A full sweep that reuses the standing pivots (a new right side every
/// step, a few contacts flipped, most rows' diagonals as the last solve
/// saw them: the sweep's four-row path) and, while the stiffnesses stand,
/// the standing part of q, gives bitwise what a solve from scratch gives;
/// so does one told that a column's stiffness changed (every third round:
/// kc alone, its row's diagonal as before, so only that word tells the
/// sweep that q's right side moved).
#[test]
fn full_sweeps_reusing_pivots_equal_a_solve_from_scratch() {
    // Chains too short for the four-row path, just long enough (n = 5,
    // rows 0-3), and long.
    for n in [2, 4, 5, 6, 9, 4 * SUM_BLOCK + 3] {
        full_sweeps_reusing_pivots_equal_a_solve_from_scratch_at(n);
    }
}

fn full_sweeps_reusing_pivots_equal_a_solve_from_scratch_at(n: usize) {
    let mut sys = system(n, 5);
    let mut s = Solver::new(n);
    s.solve(&sys, None);
    let mut rng = SplitMix64::new(8);
    for round in 0..20 {
        for _ in 0..1 + round % 3 {
            let j = (rng.next_f64() * n as f64) as usize % n;
            sys.active[j] = !sys.active[j];
        }
        for b in &mut sys.rhs {
            *b += 0.1 * (rng.next_f64() - 0.5);
        }
        let stands = round % 3 != 2;
        if !stands {
            let j = (rng.next_f64() * n as f64) as usize % n;
            sys.kc[j] *= 1.1;
        }
        let sums = s.solve_with(&sys, None, stands);
        let mut fresh = Solver::new(n);
        let fresh_sums = fresh.solve(&sys, None);
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&s.p), bits(&fresh.p), "n {n}: p, round {round}");
        assert_eq!(bits(&s.q), bits(&fresh.q), "n {n}: q, round {round}");
        assert_eq!(
            bits(&s.inv),
            bits(&fresh.inv),
            "n {n}: pivots, round {round}"
        );
        assert_eq!(
            bits(&s.kq),
            bits(&fresh.kq),
            "n {n}: q's sums, round {round}"
        );
        if stands && n > 100 {
            // The shortcut is worth something: most of q stood.
            let made: usize = s.windows.q.iter().map(|(a, b)| b - a).sum();
            assert!(made < n / 2, "n {n}, round {round}: q made at {made} rows");
        }
        assert_eq!(
            (sums.0.to_bits(), sums.1.to_bits()),
            (fresh_sums.0.to_bits(), fresh_sums.1.to_bits()),
            "n {n}: sums, round {round}"
        );
    }
}

/// The sweeps compiled for AVX and FMA give bitwise the numbers of their
/// portable build (`f64::mul_add` rounds once in both), from scratch, in
/// windowed re-solves and in full sweeps after the stiffnesses changed at
/// a few rows (the AVX build's two pairs a register, each pair's pivots
/// made anew or reused as the portable code decides: a change in the
/// first pair only, in the second only, or carried in), so every machine
/// gives the same numbers.
#[test]
fn the_fma_build_of_the_sweeps_is_bitwise_the_portable_one() {
    use crate::chain::passes::PORTABLE;
    if !crate::chain::arm::simd_available() {
        eprintln!("no AVX and FMA here: both runs take the portable code");
    }
    let n = 3 * SUM_BLOCK + 5;
    let run = |portable: bool| {
        PORTABLE.with(|p| p.set(portable));
        let mut sys = system(n, 29);
        let mut s = Solver::new(n);
        let mut out = vec![s.solve(&sys, None)];
        let mut rng = SplitMix64::new(31);
        for _ in 0..5 {
            let changes = vec![(rng.next_f64() * n as f64) as usize % n];
            sys.active[changes[0]] = !sys.active[changes[0]];
            out.push(s.solve(&sys, Some(&changes)));
        }
        for round in 0..12 {
            // A few diagonals and stiffnesses move (one row, or two rows
            // a pair or two apart, at every offset in a four), the rest
            // stand.
            for _ in 0..1 + round % 3 {
                // A row at offset round % 4 of its four (a random four).
                let j = 4 * ((rng.next_f64() * (n - 8) as f64) as usize / 4) + round % 4;
                for r in [j, j + 2 * (round % 3)] {
                    sys.diag[r] *= 1.0 + 1e-3 * rng.next_f64();
                    sys.kc[r] *= 1.0 + 1e-3 * rng.next_f64();
                }
            }
            for b in &mut sys.rhs {
                *b += 0.1 * (rng.next_f64() - 0.5);
            }
            out.push(s.solve(&sys, None));
        }
        PORTABLE.with(|p| p.set(false));
        (out, s)
    };
    let ((a, sa), (b, sb)) = (run(false), run(true));
    let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(
            (x.0.to_bits(), x.1.to_bits()),
            (y.0.to_bits(), y.1.to_bits())
        );
    }
    for (x, y, what) in [
        (&sa.p, &sb.p, "p"),
        (&sa.q, &sb.q, "q"),
        (&sa.cp, &sb.cp, "factors"),
        (&sa.inv, &sb.inv, "pivots"),
        (&sa.pf, &sb.pf, "eliminated right sides"),
    ] {
        assert_eq!(bits(x), bits(y), "{what}");
    }
}
