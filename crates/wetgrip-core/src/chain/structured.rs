//! The chain's state and its structured time step (MODEL.md 3): exact arm
//! updates eliminated into a tridiagonal system in the node heights,
//! bordered by the one rim unknown, with the contact active set iterated to
//! consistency. O(N x arms) per step, no allocation in the step.

use super::arm::{self, ArmTable, LANES};
use super::model::ChainModel;

/// Generalized-alpha parameters (Chung & Hulbert) for spectral radius rho_inf.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GenAlpha {
    /// alpha_m.
    pub am: f64,
    /// alpha_f.
    pub af: f64,
    /// Newmark beta.
    pub beta: f64,
    /// Newmark gamma.
    pub gamma: f64,
}

impl GenAlpha {
    /// The optimal parameters for high-frequency spectral radius `rho_inf` in [0, 1].
    pub fn new(rho_inf: f64) -> GenAlpha {
        let am = (2.0 * rho_inf - 1.0) / (rho_inf + 1.0);
        let af = rho_inf / (rho_inf + 1.0);
        let gamma = 0.5 - am + af;
        let beta = 0.25 * (1.0 - am + af).powi(2);
        GenAlpha {
            am,
            af,
            beta,
            gamma,
        }
    }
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

/// The state of a chain and the workspace of its step.
#[derive(Debug, Clone)]
pub struct Chain {
    /// EREs.
    pub n: usize,
    /// Arms per column and per link.
    pub na: usize,
    /// Arms lumped as pure dampers (fastest first; see [`arm::FAST_A`]):
    /// their forces are c_i tau_ref_i times `w_col` or `w_link`.
    pub fast: usize,
    /// Stride of the arm blocks in `f_col` and `f_link`: the arms after the
    /// fast ones, no padding (the arm state is the step's main memory traffic).
    pub stride: usize,
    /// The arm kernel's block span (`na` in whole chunks of four).
    span: usize,
    /// Node heights y_j, m.
    pub y: Vec<f64>,
    /// Column compressions u_j = y_j - R + L0, m.
    pub u: Vec<f64>,
    /// Rim height R, m.
    pub rim: f64,
    /// Least column compression since [`Chain::reset_range`], m.
    pub u_min: Vec<f64>,
    /// Greatest column compression since [`Chain::reset_range`], m.
    pub u_max: Vec<f64>,
    track_range: bool,
    /// Column arm forces f_ij of the arms after the fast ones, N, row-major
    /// by ERE, `stride` per ERE.
    pub f_col: Vec<f64>,
    /// Link arm forces g_ij likewise, N, row-major by link (n - 1 links).
    pub f_link: Vec<f64>,
    /// The fast column arms' common factor W (force c_i tau_ref_i W), m/s.
    pub w_col: Vec<f64>,
    /// The fast link arms' common factor, m/s.
    pub w_link: Vec<f64>,
    /// `ChainModel::fast_sums` of the fast arms.
    fast_sums: [f64; 4],
    /// Node velocities, m/s (inertia only).
    pub vel: Vec<f64>,
    /// Node accelerations, m/s^2 (inertia only).
    pub acc: Vec<f64>,
    /// Net internal force on each node at the last step (inertia only), N.
    pub f_int: Vec<f64>,
    /// Kraus storage factor s'_j per ERE (set through [`Chain::rescale`]).
    pub scale: Vec<f64>,
    inv_scale: Vec<f64>,
    link_s: Vec<f64>,
    inv_link_s: Vec<f64>,
    /// Temperature of each ERE, K.
    pub temp: Vec<f64>,
    /// Arm-table bin of each column.
    pub bin_col: Vec<u32>,
    /// Arm-table bin of each link.
    pub bin_link: Vec<u32>,
    /// Contact active set.
    pub active: Vec<bool>,
    /// Road heights under the nodes, m.
    pub w: Vec<f64>,
    /// Contact force on each node, N (up).
    pub fc: Vec<f64>,
    /// Rim reaction sum_j f_col_j, N.
    pub rim_force: f64,
    /// Dissipation of each column in the last step, J.
    pub diss_col: Vec<f64>,
    /// Dissipation of each link in the last step, J.
    pub diss_link: Vec<f64>,
    // History terms valid for the table, bins and scales in force.
    hc: Vec<f64>,
    hl: Vec<f64>,
    kc: Vec<f64>,
    kl: Vec<f64>,
    // Solver workspace.
    diag: Vec<f64>,
    rhs: Vec<f64>,
    cp: Vec<f64>,
    p: Vec<f64>,
    q: Vec<f64>,
    y_new: Vec<f64>,
    w_prev: Vec<f64>,
    fc_prev: Vec<f64>,
    mass_rhs: Vec<f64>,
    inv: Vec<f64>,
    dprev: Vec<f64>,
    pf: Vec<f64>,
    qf: Vec<f64>,
    kp_block: Vec<f64>,
    kq_block: Vec<f64>,
    dirty_block: Vec<bool>,
    changes: Vec<usize>,
    windows: Vec<(usize, usize)>,
    has_previous: bool,
}

/// The column half of the arm update: every column's arms, its dissipation,
/// history term and total force.
struct ColumnPass<'a> {
    model: &'a ChainModel,
    table: &'a ArmTable,
    rim: f64,
    y_new: &'a [f64],
    bins: &'a [u32],
    scale: &'a [f64],
    inv_scale: &'a [f64],
    stride: usize,
    u: &'a mut [f64],
    range: Option<(&'a mut [f64], &'a mut [f64])>,
    span: usize,
    f: &'a mut [f64],
    w: &'a mut [f64],
    diss: &'a mut [f64],
    stiffness: &'a [f64],
    history: &'a mut [f64],
}

impl ColumnPass<'_> {
    /// Returns (dissipation, rim reaction): sums over the columns in order.
    fn run(self) -> (f64, f64) {
        #[cfg(target_arch = "x86_64")]
        if arm::simd_available() {
            // SAFETY: AVX and FMA are present.
            return unsafe { self.run_avx() };
        }
        // SAFETY: the portable kernel has no requirement.
        unsafe { self.run_with::<false>() }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx,fma")]
    unsafe fn run_avx(self) -> (f64, f64) {
        // SAFETY: this function's features are the kernel's requirement.
        unsafe { self.run_with::<true>() }
    }

    /// # Safety
    /// With `SIMD` the CPU must have AVX and FMA.
    #[inline(always)]
    unsafe fn run_with<const SIMD: bool>(mut self) -> (f64, f64) {
        let l0 = self.model.l0_m;
        let (na, span) = (self.stride, self.span);
        let f = &mut *self.f;
        let (mut diss, mut force) = (0.0, 0.0);
        for j in 0..self.u.len() {
            let u_new = self.y_new[j] - self.rim + l0;
            let du = u_new - self.u[j];
            let row = self.table.row(self.bins[j]);
            let s = self.scale[j];
            // SAFETY: passed on from the caller.
            let inv_s = self.inv_scale[j];
            let (d, h) = unsafe {
                row.column
                    .kernel::<SIMD>(&mut f[j * na..j * na + span], du, s, inv_s)
            };
            // The fast arms: old forces c_i tau_i W, new ones c_i tau_i W'.
            let (lump, w_old) = (&row.column_fast, self.w[j]);
            let d = d + (du * w_old * lump.q_db + inv_s * w_old * w_old * lump.q_dc);
            let w_new = row.fast_rate * (s * du);
            self.w[j] = w_new;
            let h = h + w_new * lump.q_a;
            self.diss[j] = d;
            diss += d;
            self.u[j] = u_new;
            if let Some((lo, hi)) = &mut self.range {
                lo[j] = lo[j].min(u_new);
                hi[j] = hi[j].max(u_new);
            }
            // The new forces sum to kc u' + hc with this step's kc and hc.
            force += self.stiffness[j] * u_new + self.history[j];
            self.history[j] = h - s * row.column_stiffness * u_new;
        }
        (diss, force)
    }
}

/// The link half of the arm update.
struct LinkPass<'a> {
    model: &'a ChainModel,
    table: &'a ArmTable,
    y: &'a [f64],
    y_new: &'a [f64],
    bins: &'a [u32],
    scale: &'a [f64],
    inv_scale: &'a [f64],
    stride: usize,
    span: usize,
    f: &'a mut [f64],
    w: &'a mut [f64],
    diss: &'a mut [f64],
    history: &'a mut [f64],
}

impl LinkPass<'_> {
    /// Returns the dissipation summed over the links in order.
    fn run(self) -> f64 {
        if !self.model.has_links() {
            return 0.0;
        }
        #[cfg(target_arch = "x86_64")]
        if arm::simd_available() {
            // SAFETY: AVX and FMA are present.
            return unsafe { self.run_avx() };
        }
        // SAFETY: the portable kernel has no requirement.
        unsafe { self.run_with::<false>() }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx,fma")]
    unsafe fn run_avx(self) -> f64 {
        // SAFETY: this function's features are the kernel's requirement.
        unsafe { self.run_with::<true>() }
    }

    /// # Safety
    /// With `SIMD` the CPU must have AVX and FMA.
    #[inline(always)]
    unsafe fn run_with<const SIMD: bool>(self) -> f64 {
        let (na, span) = (self.stride, self.span);
        let (ratio, inv_ratio) = (self.model.link_ratio, 1.0 / self.model.link_ratio);
        let f = &mut *self.f;
        let mut diss = 0.0;
        for j in 0..self.history.len() {
            let d_old = self.y[j + 1] - self.y[j];
            let d_new = self.y_new[j + 1] - self.y_new[j];
            let row = self.table.row(self.bins[j]);
            let s = self.scale[j];
            // SAFETY: passed on from the caller.
            let (dd, inv_s) = (d_new - d_old, self.inv_scale[j]);
            // The column coefficients with the link springs' ratio folded
            // into the scale: c_ki g s = c_i g (ratio s).
            let (d, h) = unsafe {
                row.column.kernel::<SIMD>(
                    &mut f[j * na..j * na + span],
                    dd,
                    s * ratio,
                    inv_s * inv_ratio,
                )
            };
            let (lump, w_old) = (&row.link_fast, self.w[j]);
            let d = d + (dd * w_old * lump.q_db + inv_s * w_old * w_old * lump.q_dc);
            let w_new = row.fast_rate * (s * dd);
            self.w[j] = w_new;
            let h = h + w_new * lump.q_a;
            self.diss[j] = d;
            diss += d;
            self.history[j] = h - s * row.link_stiffness * d_new;
        }
        diss
    }
}

/// The rows of the bordered tridiagonal system that do not depend on contact.
struct Rows<'a> {
    diag: &'a [f64],
    rhs: &'a [f64],
    kc: &'a [f64],
    kl: &'a [f64],
}

/// The forward elimination's outputs: super-diagonal factors and the two
/// eliminated right sides, with the pivots' inverses and the diagonal they
/// came from, kept across solves.
struct Sweep<'a> {
    cp: &'a mut [f64],
    inv: &'a mut [f64],
    dprev: &'a mut [f64],
    pf: &'a mut [f64],
    qf: &'a mut [f64],
}

/// Forward elimination of the Thomas algorithm for A p = b and A q = kc,
/// contact springs `c_asp` added on the active rows. A is a diagonally
/// dominant M-matrix: no pivoting.
///
/// The pivots depend only on the diagonal: where a row's diagonal and the
/// row above's factor are bitwise what the last solve saw, its pivot inverse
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
fn forward(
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
    let all = [0usize];
    let (starts, local) = match changes {
        Some(c) => (c, true),
        None => (&all[..], false),
    };
    let mut next = 0;
    while next < starts.len() {
        let start = starts[next];
        let (mut cp_prev, mut pf_prev, mut qf_prev, mut kl_prev) = if start == 0 {
            (0.0, 0.0, 0.0, 0.0)
        } else {
            (cp[start - 1], pf[start - 1], qf[start - 1], kl[start - 1])
        };
        // Whether the factor of the row above changed in this sweep.
        let mut carry = start == 0 && dprev[0].is_nan();
        let mut end = n;
        for j in start..n {
            while next < starts.len() && starts[next] <= j {
                next += 1;
            }
            let cj = if active[j] { c_asp } else { 0.0 };
            let d = diag[j] + cj;
            let i = if carry || d.to_bits() != dprev[j].to_bits() {
                let i = 1.0 / (d + kl_prev * cp_prev);
                let c = if j + 1 < n { -kl[j] * i } else { 0.0 };
                carry = c.to_bits() != cp[j].to_bits();
                cp[j] = c;
                inv[j] = i;
                dprev[j] = d;
                i
            } else {
                carry = false;
                inv[j]
            };
            cp_prev = cp[j];
            // kl_prev i is off the dependency chain: one multiply and one add
            // per row on it instead of two multiplies and an add.
            let b = kl_prev * i;
            pf_prev = (rhs[j] + cj * w[j]) * i + b * pf_prev;
            qf_prev = kc[j] * i + b * qf_prev;
            let changed_here = starts.get(next.wrapping_sub(1)) == Some(&j);
            if local
                && !changed_here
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

/// Rows per block of the rim sums: a local re-solve recomputes only the
/// blocks it touched, and the total adds the blocks in a fixed order.
const SUM_BLOCK: usize = 512;

/// The back substitution's state kept across solves: p, q and the rim sums
/// per block.
struct Back<'a> {
    p: &'a mut [f64],
    q: &'a mut [f64],
    kp: &'a mut [f64],
    kq: &'a mut [f64],
    dirty: &'a mut [bool],
}

/// Back substitution into p and q over the rows the forward `windows`
/// changed; returns (sum kc p, sum kc (q - 1)) for the rim equation.
///
/// Above a window's end nothing changed; below its start the forward
/// outputs are the old ones, so the substitution leaves the window at the
/// first such row that comes out bitwise as before and goes on at the next
/// window down. Only the sums of blocks it rewrote are recomputed.
#[inline(never)]
fn backward(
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
        let (mut lo, mut j) = windows[wi];
        // cp[n - 1] is 0: the last row needs no value above it.
        let (mut pn, mut qn) = if j == n { (0.0, 0.0) } else { (p[j], q[j]) };
        while j > 0 {
            j -= 1;
            // Running into a lower window before settling: it merges.
            while wi > 0 && j < windows[wi - 1].1 {
                wi -= 1;
                lo = lo.min(windows[wi].0);
            }
            let pj = pf[j] - cp[j] * pn;
            let qj = qf[j] - cp[j] * qn;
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
        let (mut sp, mut sq) = (0.0, 0.0);
        for j in blk * SUM_BLOCK..((blk + 1) * SUM_BLOCK).min(n) {
            sp += kc[j] * p[j];
            sq += kc[j] * (q[j] - 1.0);
        }
        b.kp[blk] = sp;
        b.kq[blk] = sq;
    }
    (b.kp.iter().sum(), b.kq.iter().sum())
}

impl Chain {
    /// A chain at rest with its nodes at height `y0_m` (the rim L0 above):
    /// no compression, arms relaxed, all at `t0_k`.
    pub fn new(model: &ChainModel, y0_m: f64, t0_k: f64) -> Chain {
        let rim_m = y0_m + model.l0_m;
        let n = model.n;
        let na = model.arms();
        let stride = na;
        // A block's last chunk reads past it: the arrays end in that many spare zeros.
        let span = na.div_ceil(LANES) * LANES;
        let nl = n.saturating_sub(1);
        Chain {
            n,
            na,
            fast: 0,
            stride,
            span,
            w_col: vec![0.0; n],
            w_link: vec![0.0; nl],
            fast_sums: [0.0; 4],
            y: vec![y0_m; n],
            u: vec![0.0; n],
            rim: rim_m,
            u_min: vec![0.0; n],
            u_max: vec![0.0; n],
            track_range: false,
            f_col: vec![0.0; n * stride + span - na],
            f_link: vec![0.0; nl * stride + span - na],
            vel: vec![0.0; n],
            acc: vec![0.0; n],
            f_int: vec![0.0; n],
            scale: vec![1.0; n],
            inv_scale: vec![1.0; n],
            link_s: vec![1.0; nl],
            inv_link_s: vec![1.0; nl],
            temp: vec![t0_k; n],
            bin_col: vec![0; n],
            bin_link: vec![0; nl],
            active: vec![false; n],
            w: vec![0.0; n],
            fc: vec![0.0; n],
            rim_force: 0.0,
            diss_col: vec![0.0; n],
            diss_link: vec![0.0; nl],
            hc: vec![0.0; n],
            hl: vec![0.0; nl],
            kc: vec![0.0; n],
            kl: vec![0.0; nl],
            diag: vec![0.0; n],
            rhs: vec![0.0; n],
            cp: vec![0.0; n],
            p: vec![0.0; n],
            q: vec![0.0; n],
            y_new: vec![0.0; n],
            w_prev: vec![0.0; n],
            fc_prev: vec![0.0; n],
            mass_rhs: vec![0.0; n],
            inv: vec![0.0; n],
            // NaN never equals a diagonal: the first solve factorises every row.
            dprev: vec![f64::NAN; n],
            pf: vec![0.0; n],
            qf: vec![0.0; n],
            kp_block: vec![0.0; n.div_ceil(SUM_BLOCK)],
            kq_block: vec![0.0; n.div_ceil(SUM_BLOCK)],
            dirty_block: vec![false; n.div_ceil(SUM_BLOCK)],
            // Room for every row up front: the step never allocates.
            changes: Vec::with_capacity(n),
            windows: Vec::with_capacity(n),
            has_previous: false,
        }
    }

    /// Force of column arm `i` (model order) of ERE `j`, N.
    pub fn column_arm_force(&self, model: &ChainModel, j: usize, i: usize) -> f64 {
        if i < self.fast {
            model.c_arm[i] * model.tau_ref_s[i] * self.w_col[j]
        } else {
            self.f_col[j * self.stride + i - self.fast]
        }
    }

    /// Force of link arm `i` of link `j`, N.
    pub fn link_arm_force(&self, model: &ChainModel, j: usize, i: usize) -> f64 {
        if i < self.fast {
            model.ck_arm[i] * model.tau_ref_s[i] * self.w_link[j]
        } else {
            self.f_link[j * self.stride + i - self.fast]
        }
    }

    /// Every column arm force, N, row-major by ERE.
    pub fn column_arm_forces(&self, model: &ChainModel) -> Vec<f64> {
        (0..self.n)
            .flat_map(|j| (0..self.na).map(move |i| self.column_arm_force(model, j, i)))
            .collect()
    }

    /// Every link arm force, N, row-major by link.
    pub fn link_arm_forces(&self, model: &ChainModel) -> Vec<f64> {
        (0..self.n.saturating_sub(1))
            .flat_map(|j| (0..self.na).map(move |i| self.link_arm_force(model, j, i)))
            .collect()
    }

    /// Starts tracking each column's compression range (`u_min`, `u_max`)
    /// from the current compressions; every step widens it.
    pub fn reset_range(&mut self) {
        self.u_min.copy_from_slice(&self.u);
        self.u_max.copy_from_slice(&self.u);
        self.track_range = true;
    }

    /// Moves to a table that lumps `fast` arms (its [`ArmTable::fast`]).
    /// Arms that stop being lumped get their forces back as state; arms can
    /// start being lumped only while the chain is relaxed (no arm force),
    /// since a lump holds forces of one fixed shape.
    pub fn relayout(&mut self, model: &ChainModel, fast: usize) {
        if fast == self.fast {
            return;
        }
        let relaxed = self.f_col.iter().chain(&self.f_link).all(|&f| f == 0.0)
            && self.w_col.iter().chain(&self.w_link).all(|&w| w == 0.0);
        assert!(
            fast < self.fast || relaxed,
            "arms can start being lumped only on a relaxed chain"
        );
        let (na, nl) = (self.na, self.n.saturating_sub(1));
        let col = self.column_arm_forces(model);
        let link = self.link_arm_forces(model);
        let stride = na - fast;
        let span = stride.div_ceil(LANES) * LANES;
        let pad = span - stride;
        self.f_col = vec![0.0; self.n * stride + pad];
        self.f_link = vec![0.0; nl * stride + pad];
        for j in 0..self.n {
            self.f_col[j * stride..(j + 1) * stride]
                .copy_from_slice(&col[j * na + fast..(j + 1) * na]);
        }
        for j in 0..nl {
            self.f_link[j * stride..(j + 1) * stride]
                .copy_from_slice(&link[j * na + fast..(j + 1) * na]);
        }
        self.fast = fast;
        self.stride = stride;
        self.span = span;
        self.fast_sums = model.fast_sums(fast);
    }

    /// Link stretch d_j = y_(j+1) - y_j, m.
    #[inline]
    pub fn stretch(&self, j: usize) -> f64 {
        self.y[j + 1] - self.y[j]
    }

    /// Mean strain scale of link j.
    #[inline]
    fn link_scale(&self, j: usize) -> f64 {
        0.5 * (self.scale[j] + self.scale[j + 1])
    }

    /// Recomputes every history term and algorithmic stiffness for `table`
    /// (after a change of step size, scales or many bins).
    pub fn refresh_history(&mut self, model: &ChainModel, table: &ArmTable) {
        for j in 0..self.n {
            self.refresh_column(model, table, j);
        }
        for j in 0..self.n.saturating_sub(1) {
            self.refresh_link(model, table, j);
        }
    }

    /// History and stiffness of column j: f_col^(n+1) = kc u^(n+1) + hc.
    pub fn refresh_column(&mut self, model: &ChainModel, table: &ArmTable, j: usize) {
        let row = table.row(self.bin_col[j]);
        let s = self.scale[j];
        let f = &self.f_col[j * self.stride..(j + 1) * self.stride];
        let h = row.column.dot_a(f) + self.w_col[j] * row.column_fast.q_a;
        self.hc[j] = h - s * row.column_stiffness * self.u[j];
        self.kc[j] = s * (model.c0 + row.column_stiffness);
    }

    /// History and stiffness of link j: g^(n+1) = kl d^(n+1) + hl.
    pub fn refresh_link(&mut self, model: &ChainModel, table: &ArmTable, j: usize) {
        let row = table.row(self.bin_link[j]);
        let s = self.link_scale(j);
        let g = &self.f_link[j * self.stride..(j + 1) * self.stride];
        let h = row.column.dot_a(g) + self.w_link[j] * row.link_fast.q_a;
        self.hl[j] = h - s * row.link_stiffness * self.stretch(j);
        self.kl[j] = s * (model.ck0 + row.link_stiffness);
    }

    /// Sets the road heights under the nodes and recomputes contact forces
    /// for the current heights (used before the first step).
    pub fn set_road(&mut self, model: &ChainModel, w: &[f64]) {
        self.w.copy_from_slice(w);
        for j in 0..self.n {
            let pen = self.w[j] - self.y[j];
            self.active[j] = pen > 0.0;
            self.fc[j] = if pen > 0.0 { model.c_asp * pen } else { 0.0 };
        }
    }

    /// Total column force of ERE j at the current state, N.
    pub fn column_force(&self, model: &ChainModel, j: usize) -> f64 {
        let f: f64 = self.f_col[j * self.stride..(j + 1) * self.stride]
            .iter()
            .sum::<f64>()
            + self.w_col[j] * self.fast_sums[0];
        self.scale[j] * model.c0 * self.u[j] + f
    }

    /// One step of length `dt` to road heights `w_new`, rim driven by `drive`.
    ///
    /// With inertia (`model.mass_kg > 0`) the node balance is integrated by
    /// generalized-alpha `ga`; without, it is quasi-static.
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        model: &ChainModel,
        table: &ArmTable,
        w_new: &[f64],
        drive: RimDrive,
        dt: f64,
        ga: &GenAlpha,
        max_iterations: usize,
        two_threads: bool,
    ) -> Result<StepOutcome, StepFailure> {
        assert_eq!(
            table.fast(),
            self.fast,
            "the chain is laid out for its table"
        );
        let n = self.n;
        let l0 = model.l0_m;
        let c_asp = model.c_asp;
        let m = model.mass_kg;
        let rim_old = self.rim;
        let rim_force_old = self.rim_force;

        // Inertia: the mass term's diagonal and the known part of its right side.
        let mass_diag = if m > 0.0 {
            m * (1.0 - ga.am) / ((1.0 - ga.af) * ga.beta * dt * dt)
        } else {
            0.0
        };
        if m > 0.0 {
            let c1 = 1.0 / (ga.beta * dt * dt);
            let c2 = 1.0 / (2.0 * ga.beta) - 1.0;
            for j in 0..n {
                let pred =
                    m * (1.0 - ga.am) * ((self.y[j] + dt * self.vel[j]) * c1 + c2 * self.acc[j]);
                self.mass_rhs[j] =
                    (pred - ga.am * m * self.acc[j] - ga.af * self.f_int[j]) / (1.0 - ga.af);
            }
        }

        // The parts of A and b that do not depend on the contact set, in one
        // pass: row j takes link j - 1, then link j (link j joins rows j and
        // j + 1), then the mass term, the order of separate passes per link.
        let nl = n.saturating_sub(1);
        let (kc, hc, kl, hl) = (&self.kc[..n], &self.hc[..n], &self.kl[..nl], &self.hl[..nl]);
        let (diag, rhs, mass_rhs) = (&mut self.diag[..n], &mut self.rhs[..n], &self.mass_rhs[..n]);
        for j in 0..n {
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
            diag[j] = d;
            rhs[j] = b;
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
        if self.has_previous {
            for j in 0..n {
                // After the last step's swap, y_new holds the heights before it.
                let predicted = 2.0 * self.y[j] - self.y_new[j];
                self.active[j] = w_new[j] >= predicted;
            }
        } else {
            for j in 0..n {
                self.active[j] = self.active[j] || w_new[j] >= self.y[j];
            }
        }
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
                    &self.y_new
                };
                let nearest = (0..n)
                    .max_by(|&a, &b| (w_new[a] - estimate[a]).total_cmp(&(w_new[b] - estimate[b])))
                    .ok_or(StepFailure::NoContact)?;
                self.active[nearest] = true;
                full = true;
            }
            forward(
                (!full).then_some(&self.changes[..]),
                c_asp,
                w_new,
                &self.active,
                Rows {
                    diag: &self.diag,
                    rhs: &self.rhs,
                    kc: &self.kc,
                    kl: &self.kl,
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
            let (kp, kq) = backward(
                &self.windows,
                &self.kc,
                &self.cp,
                &self.pf,
                &self.qf,
                Back {
                    p: &mut self.p,
                    q: &mut self.q,
                    kp: &mut self.kp_block,
                    kq: &mut self.kq_block,
                    dirty: &mut self.dirty_block,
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
            self.changes.clear();
            let (p, q, y_new, active) = (
                &self.p[..n],
                &self.q[..n],
                &mut self.y_new[..n],
                &mut self.active[..n],
            );
            for ((y, p), q) in y_new.iter_mut().zip(p).zip(q) {
                *y = p + rim * q;
            }
            for (j, ((a, w), y)) in active.iter_mut().zip(&w_new[..n]).zip(&*y_new).enumerate() {
                let now = w - y > 0.0;
                if now != *a {
                    self.changes.push(j);
                    *a = now;
                }
            }
            if self.changes.is_empty() {
                self.rim = rim;
                break;
            }
            full = false;
        }

        // Inertia bookkeeping (Newmark relations).
        if m > 0.0 {
            let c1 = 1.0 / (ga.beta * dt * dt);
            let c2 = 1.0 / (2.0 * ga.beta) - 1.0;
            for j in 0..n {
                let a_new = (self.y_new[j] - self.y[j] - dt * self.vel[j]) * c1 - c2 * self.acc[j];
                self.vel[j] += dt * ((1.0 - ga.gamma) * self.acc[j] + ga.gamma * a_new);
                self.acc[j] = a_new;
            }
        }

        // Arms: exact update, dissipation, and next step's history, fused in
        // one pass over the arm states; columns and links are independent
        // and may run on two threads. Each pass sums its own totals in ERE
        // order, so the numbers do not depend on that choice.
        let columns = ColumnPass {
            model,
            table,
            rim: self.rim,
            y_new: &self.y_new,
            bins: &self.bin_col,
            scale: &self.scale,
            inv_scale: &self.inv_scale,
            stride: self.stride,
            span: self.span,
            u: &mut self.u,
            range: self
                .track_range
                .then_some((&mut self.u_min[..], &mut self.u_max[..])),
            f: &mut self.f_col,
            w: &mut self.w_col,
            diss: &mut self.diss_col,
            stiffness: &self.kc,
            history: &mut self.hc,
        };
        let links = LinkPass {
            model,
            table,
            y: &self.y,
            y_new: &self.y_new,
            bins: &self.bin_link,
            scale: &self.link_s,
            inv_scale: &self.inv_link_s,
            stride: self.stride,
            span: self.span,
            f: &mut self.f_link,
            w: &mut self.w_link,
            diss: &mut self.diss_link,
            history: &mut self.hl,
        };
        let ((diss_col, rim_force), diss_link) = if two_threads {
            std::thread::scope(|sc| {
                let l = sc.spawn(move || links.run());
                let c = columns.run();
                (c, l.join().expect("the link pass does not panic"))
            })
        } else {
            (columns.run(), links.run())
        };
        let dissipation = diss_col + diss_link;

        // Contact forces and the road's work (trapezoid in the road's rise).
        std::mem::swap(&mut self.w_prev, &mut self.w);
        std::mem::swap(&mut self.fc_prev, &mut self.fc);
        self.w.copy_from_slice(w_new);
        std::mem::swap(&mut self.y, &mut self.y_new);
        self.has_previous = true;
        let mut part = [0.0f64; 4];
        let (w, y, active, fc, fc_prev, w_prev) = (
            &self.w[..n],
            &self.y[..n],
            &self.active[..n],
            &mut self.fc[..n],
            &self.fc_prev[..n],
            &self.w_prev[..n],
        );
        for j in 0..n {
            let pen = w[j] - y[j];
            fc[j] = if active[j] { c_asp * pen } else { 0.0 };
            part[j % 4] += 0.5 * (fc_prev[j] + fc[j]) * (w[j] - w_prev[j]);
        }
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
        })
    }

    /// Net internal force per node, f_col - (g_j - g_(j-1)) - f_contact (inertia's history).
    pub fn update_internal_forces(&mut self, model: &ChainModel) {
        let n = self.n;
        let lanes = self.stride;
        for j in 0..n {
            let f: f64 = self.f_col[j * lanes..(j + 1) * lanes].iter().sum::<f64>()
                + self.w_col[j] * self.fast_sums[0];
            self.f_int[j] = self.scale[j] * model.c0 * self.u[j] + f - self.fc[j];
        }
        for j in 0..n.saturating_sub(1) {
            let s = self.link_scale(j);
            let g: f64 = self.f_link[j * lanes..(j + 1) * lanes].iter().sum::<f64>()
                + self.w_link[j] * self.fast_sums[2]
                + s * model.ck0 * self.stretch(j);
            self.f_int[j] -= g;
            self.f_int[j + 1] += g;
        }
    }

    /// Energy stored in springs (equilibrium, arm, link, contact) and, with
    /// inertia, the nodes' kinetic energy, J.
    pub fn stored_energy(&self, model: &ChainModel) -> f64 {
        let lanes = self.stride;
        let mut e = 0.0;
        for j in 0..self.n {
            let s = self.scale[j];
            e += 0.5 * s * model.c0 * self.u[j] * self.u[j];
            for (f, c) in self.f_col[j * lanes..(j + 1) * lanes]
                .iter()
                .zip(&model.c_arm[self.fast..])
            {
                e += 0.5 * f * f / (s * c);
            }
            // Fast arms: sum (c_i tau_i W)^2 / (2 s c_i).
            e += 0.5 * self.w_col[j] * self.w_col[j] * self.fast_sums[1] / s;
            let pen = self.w[j] - self.y[j];
            if self.active[j] {
                e += 0.5 * model.c_asp * pen * pen;
            }
            e += 0.5 * model.mass_kg * self.vel[j] * self.vel[j];
        }
        let links = if model.has_links() {
            self.n.saturating_sub(1)
        } else {
            0
        };
        for j in 0..links {
            let s = self.link_scale(j);
            let d = self.stretch(j);
            e += 0.5 * s * model.ck0 * d * d;
            for (g, c) in self.f_link[j * lanes..(j + 1) * lanes]
                .iter()
                .zip(&model.ck_arm[self.fast..])
            {
                e += 0.5 * g * g / (s * c);
            }
            e += 0.5 * self.w_link[j] * self.w_link[j] * self.fast_sums[3] / s;
        }
        e
    }

    /// [`Chain::rescale`] without booking, then [`Chain::refresh_history`]
    /// for `table`, in one pass over the arm blocks (each scaled, summed and
    /// refreshed while in cache): the penetration module's every step.
    /// The numbers are those of the two calls, bit for bit.
    pub fn rescale_and_refresh(&mut self, model: &ChainModel, table: &ArmTable, new_scale: &[f64]) {
        self.rescale_pass(model, new_scale, Some(table));
    }

    /// The one pass of [`Chain::rescale`] and [`Chain::rescale_and_refresh`]:
    /// ERE j's forces scale with its springs, then link j - 1's (both its
    /// EREs have their new scales by then), each refreshed for `refresh`
    /// when given; the rim force is summed in the same order.
    fn rescale_pass(&mut self, model: &ChainModel, new_scale: &[f64], refresh: Option<&ArmTable>) {
        let lanes = self.stride;
        let mut prev_old = 0.0;
        let mut rf = 0.0;
        for j in 0..self.n {
            let old = self.scale[j];
            let r = new_scale[j] / old;
            if r != 1.0 {
                self.f_col[j * lanes..(j + 1) * lanes]
                    .iter_mut()
                    .for_each(|f| *f *= r);
                self.w_col[j] *= r;
            }
            self.scale[j] = new_scale[j];
            self.inv_scale[j] = 1.0 / self.scale[j];
            if j > 0 {
                let l = j - 1;
                let old_link = 0.5 * (prev_old + old);
                self.link_s[l] = self.link_scale(l);
                self.inv_link_s[l] = 1.0 / self.link_s[l];
                let r = self.link_s[l] / old_link;
                if r != 1.0 {
                    self.f_link[l * lanes..(l + 1) * lanes]
                        .iter_mut()
                        .for_each(|g| *g *= r);
                    self.w_link[l] *= r;
                }
                if let Some(table) = refresh {
                    self.refresh_link(model, table, l);
                }
            }
            rf += self.column_force(model, j);
            if let Some(table) = refresh {
                self.refresh_column(model, table, j);
            }
            prev_old = old;
        }
        self.rim_force = rf;
        if model.mass_kg > 0.0 {
            self.update_internal_forces(model);
        }
    }

    /// Sets new Kraus scales, keeping the arms' inner displacements: forces
    /// scale with their springs. With `book`, returns the jump of stored
    /// energy (J) that the change of stiffness caused (the caller books it as
    /// softening); without, 0.
    /// History terms must be refreshed afterwards.
    pub fn rescale(&mut self, model: &ChainModel, new_scale: &[f64], book: bool) -> f64 {
        let before = if book { self.stored_energy(model) } else { 0.0 };
        self.rescale_pass(model, new_scale, None);
        if book {
            self.stored_energy(model) - before
        } else {
            0.0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::chain::road::Road;
    use crate::chain::ChainSettings;
    use crate::material::Material;
    use crate::texture::synth::SelfAffine;
    use crate::texture::{PreparedProfile, Profile};

    /// The penetration module's fused rescale and refresh gives bitwise
    /// what [`Chain::rescale`] (without booking) and then
    /// [`Chain::refresh_history`] give, on a chain with arbitrary forces,
    /// heights, bins and scales; and the forces are those scaled from
    /// scratch: each column's by s'_new / s'_old, each link's by the ratio
    /// of its two EREs' mean scales.
    #[test]
    fn fused_rescale_and_refresh_equals_the_two_passes() {
        let material = Material::builtin();
        let s = ChainSettings {
            elements: 300,
            ..ChainSettings::default()
        };
        let model = ChainModel::new(&material, &s);
        let n = model.n;
        let mut table = ArmTable::new(&model, 293.15, 1e-6, usize::MAX);
        let mut chain = Chain::new(&model, 0.0, 293.15);
        chain.relayout(&model, table.fast());
        let mut rng = crate::texture::synth::SplitMix64::new(21);
        for f in chain.f_col.iter_mut().chain(chain.f_link.iter_mut()) {
            *f = (rng.next_f64() - 0.5) * 10.0;
        }
        for j in 0..n {
            chain.y[j] = (rng.next_f64() - 0.5) * 1e-4;
            chain.u[j] = rng.next_f64() * 1e-4;
            chain.w_col[j] = rng.next_f64() * 1e-3;
            chain.bin_col[j] = (rng.next_f64() * 20.0) as u32;
            table.ensure(chain.bin_col[j], &model);
        }
        for j in 0..n - 1 {
            chain.w_link[j] = rng.next_f64() * 1e-3;
            chain.bin_link[j] = (rng.next_f64() * 20.0) as u32;
            table.ensure(chain.bin_link[j], &model);
        }
        for round in 0..3 {
            // Some scales unchanged (r = 1 skips the scaling), most not.
            let scales: Vec<f64> = (0..n)
                .map(|j| {
                    if j % 7 == round {
                        chain.scale[j]
                    } else {
                        0.5 + rng.next_f64()
                    }
                })
                .collect();
            let mut two = chain.clone();
            let lanes = chain.stride;
            let col_ratio: Vec<f64> = (0..n).map(|j| scales[j] / chain.scale[j]).collect();
            let link_ratio: Vec<f64> = (0..n - 1)
                .map(|j| (scales[j] + scales[j + 1]) / (chain.scale[j] + chain.scale[j + 1]))
                .collect();
            let (f_col, f_link) = (chain.f_col.clone(), chain.f_link.clone());
            two.rescale(&model, &scales, false);
            two.refresh_history(&model, &table);
            chain.rescale_and_refresh(&model, &table, &scales);
            for (i, (a, b)) in chain.f_col.iter().zip(&f_col).enumerate() {
                let want = b * col_ratio[i / lanes];
                assert!((a - want).abs() <= 1e-14 * want.abs(), "column force {i}");
            }
            for (i, (a, b)) in chain.f_link[..(n - 1) * lanes]
                .iter()
                .zip(&f_link)
                .enumerate()
            {
                let want = b * link_ratio[i / lanes];
                assert!((a - want).abs() <= 1e-14 * want.abs(), "link force {i}");
            }
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            for (a, b) in [
                (&chain.f_col, &two.f_col),
                (&chain.f_link, &two.f_link),
                (&chain.w_col, &two.w_col),
                (&chain.w_link, &two.w_link),
                (&chain.scale, &two.scale),
                (&chain.inv_scale, &two.inv_scale),
                (&chain.link_s, &two.link_s),
                (&chain.inv_link_s, &two.inv_link_s),
                (&chain.hc, &two.hc),
                (&chain.kc, &two.kc),
                (&chain.hl, &two.hl),
                (&chain.kl, &two.kl),
            ] {
                assert_eq!(bits(a), bits(b), "round {round}");
            }
            assert_eq!(chain.rim_force.to_bits(), two.rim_force.to_bits());
            assert!(chain.rim_force != 0.0 && chain.hc.iter().any(|&h| h != 0.0));
        }
    }

    /// The local re-solves (forward sweep ending where its outputs repeat,
    /// back substitution ending where they repeat, rim sums per block) give
    /// bitwise the solution of a sweep from scratch, on a chain long enough
    /// for many sum blocks and many contact changes per step.
    #[test]
    fn local_resolves_equal_a_solve_from_scratch() {
        let material = Material::builtin();
        let s = ChainSettings {
            elements: 6000,
            spacing_m: 5e-6,
            ..ChainSettings::default()
        };
        let model = ChainModel::new(&material, &s);
        let n = model.n;
        let dx = 2.5e-6;
        let count = (0.05 / dx) as usize;
        let h = SelfAffine {
            n: count,
            dx_m: dx,
            hurst: 0.8,
            rolloff_wavelength_m: 5e-3,
            rms_m: 0.5e-3,
            seed: 5,
        }
        .generate();
        let profile = Profile::from_pairs((0..count).map(|i| i as f64 * dx).collect(), h).unwrap();
        let prepared = PreparedProfile::new(&profile, 0.1).unwrap();
        let road = Road::new(&prepared, 0.0, 0.04, 2.5e-6, s.spacing_m, false).unwrap();
        let mut w = vec![0.0; n];
        road.fill(0, &mut w);
        let w_max = w.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        let mut chain = Chain::new(&model, w_max, 293.15);
        chain.set_road(&model, &w);
        let mut table = ArmTable::new(&model, 293.15, 1e-6, usize::MAX);
        chain.relayout(&model, table.fast());
        table.ensure(0, &model);
        chain.refresh_history(&model, &table);
        let ga = GenAlpha::new(0.8);
        let f_n = 0.2e6 * s.contact_length_m();
        let mut resolves = 0;
        for k in 1..=80 {
            if k > 40 {
                road.fill(k - 40, &mut w);
            }
            let force = f_n * (k.min(40) as f64 / 40.0);
            let out = chain
                .step(
                    &model,
                    &table,
                    &w,
                    RimDrive::Load(force),
                    1e-6,
                    &ga,
                    100,
                    false,
                )
                .unwrap();
            resolves += out.iterations - 1;
            // The step's last system (its diagonal, right side and final
            // contact set are still in the workspace), solved from scratch.
            let mut fresh = chain.clone();
            fresh.dprev.fill(f64::NAN);
            let mut windows = Vec::new();
            forward(
                None,
                model.c_asp,
                &fresh.w,
                &fresh.active,
                Rows {
                    diag: &fresh.diag,
                    rhs: &fresh.rhs,
                    kc: &chain.kc,
                    kl: &chain.kl,
                },
                Sweep {
                    cp: &mut fresh.cp,
                    inv: &mut fresh.inv,
                    dprev: &mut fresh.dprev,
                    pf: &mut fresh.pf,
                    qf: &mut fresh.qf,
                },
                &mut windows,
            );
            assert_eq!(windows, vec![(0, n)]);
            fresh.dirty_block.fill(true);
            let sums = backward(
                &windows,
                &chain.kc,
                &fresh.cp,
                &fresh.pf,
                &fresh.qf,
                Back {
                    p: &mut fresh.p,
                    q: &mut fresh.q,
                    kp: &mut fresh.kp_block,
                    kq: &mut fresh.kq_block,
                    dirty: &mut fresh.dirty_block,
                },
            );
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&fresh.p), bits(&chain.p), "p at step {k}");
            assert_eq!(bits(&fresh.q), bits(&chain.q), "q at step {k}");
            assert_eq!(
                bits(&fresh.kp_block),
                bits(&chain.kp_block),
                "sums at step {k}"
            );
            let (kp, kq) = (
                chain.kp_block.iter().sum::<f64>(),
                chain.kq_block.iter().sum::<f64>(),
            );
            assert_eq!(
                (sums.0.to_bits(), sums.1.to_bits()),
                (kp.to_bits(), kq.to_bits())
            );
            for j in 0..n {
                assert_eq!(
                    chain.y[j].to_bits(),
                    (chain.p[j] + chain.rim * chain.q[j]).to_bits()
                );
            }
        }
        // The test is only worth something if steps did re-solve.
        assert!(resolves > 40, "only {resolves} re-solves in 80 steps");
    }
}
