//! The state of an ERE chain (MODEL.md 3): node heights, column
//! compressions, arm forces, strain scales, temperatures, contact, and the
//! workspace of its step; the operations on it between steps (layout,
//! history refresh, Kraus rescale, stored energy).

// The chain's arrays are index-parallel.
#![allow(clippy::needless_range_loop)]

use super::arm::{block_at, group_times, slot, state_len, ArmCoef, ArmForce, SlowSums, GROUP};
use super::model::ChainModel;
use super::table::ArmTable;
use super::tridiag::{Windows, SUM_BLOCK};

/// Lanes of the ramp loop's partial sums (one AVX register of them).
const LANES: usize = 4;

/// The state of a chain and the workspace of its step.
#[derive(Debug, Clone)]
pub struct Chain {
    /// EREs.
    pub(super) n: usize,
    /// Arms per column and per link.
    pub(super) na: usize,
    /// Arms lumped as pure dampers (fastest first; see [`arm::FAST_A`]):
    /// their forces are c_i tau_ref_i times `w_col` or `w_link`.
    pub(super) fast: usize,
    /// Arms lumped as slow (slowest last; see [`super::arm::SLOW_XI`]): their
    /// forces are s c_i (u - G / tau_ref_i) with G in `g_col` or `g_link`.
    pub(super) slow: usize,
    /// Arms in state per column and per link in `f_col` and `f_link`: the
    /// arms between the fast and the slow ones, no padding within a block
    /// (the arm state is the step's main memory traffic; the last group of
    /// eight blocks is padded to whole).
    pub(super) stride: usize,
    /// Node heights y_j, m.
    pub(super) y: Vec<f64>,
    /// Column compressions u_j = y_j - R + L0, m.
    pub(super) u: Vec<f64>,
    /// Rim height R, m.
    pub(super) rim: f64,
    /// Least column compression since [`Chain::reset_range`], m.
    pub(super) u_min: Vec<f64>,
    /// Greatest column compression since [`Chain::reset_range`], m.
    pub(super) u_max: Vec<f64>,
    pub(super) track_range: bool,
    /// Column arm forces f_ij of the stateful arms (between the fast and the
    /// slow ones), N, `stride` per ERE, in groups of eight EREs
    /// ([`super::arm::slot`]), kept in single precision ([`ArmForce`]:
    /// the step computes in f64 and rounds each new force once).
    pub(super) f_col: Vec<ArmForce>,
    /// Link arm forces g_ij likewise, N, by link (n - 1 links).
    pub(super) f_link: Vec<ArmForce>,
    /// The fast column arms' common factor W (force c_i tau_ref_i W), m/s.
    pub(super) w_col: Vec<f64>,
    /// The fast link arms' common factor, m/s.
    pub(super) w_link: Vec<f64>,
    /// `ChainModel::fast_sums` of the fast arms.
    pub(super) fast_sums: [f64; 4],
    /// Each column's integral of its compression over reduced time since
    /// rest, G = int u dxi, m s (slow arms only).
    pub(super) g_col: Vec<f64>,
    /// Each link's integral of its stretch likewise, m s.
    pub(super) g_link: Vec<f64>,
    /// The slow arms' sums, of the column springs and of the link springs.
    pub(super) slow_sums: [SlowSums; 2],
    /// Reduced time since rest, s: at least every column's and link's (each
    /// step adds the hottest bin's), what [`super::arm::SLOW_XI`] bounds.
    pub(super) xi: f64,
    /// The hottest arm-table bin of any column or link.
    pub(super) bin_hot: u32,
    /// Node velocities, m/s (inertia only).
    pub(super) vel: Vec<f64>,
    /// Node accelerations, m/s^2 (inertia only).
    pub(super) acc: Vec<f64>,
    /// Net internal force on each node at the last step (inertia only), N.
    pub(super) f_int: Vec<f64>,
    /// Kraus storage factor s'_j per ERE (set through [`Chain::rescale`]).
    pub(super) scale: Vec<f64>,
    pub(super) link_s: Vec<f64>,
    /// Temperature of each ERE, K.
    pub(super) temp: Vec<f64>,
    /// Arm-table bin of each column.
    pub(super) bin_col: Vec<u32>,
    /// Arm-table bin of each link.
    pub(super) bin_link: Vec<u32>,
    /// Contact active set.
    pub(super) active: Vec<bool>,
    /// Road heights under the nodes, m.
    pub(super) w: Vec<f64>,
    /// Contact force on each node, N (up).
    pub(super) fc: Vec<f64>,
    /// Rim reaction sum_j f_col_j, N.
    pub(super) rim_force: f64,
    /// Dissipation of each column in the last step, J.
    pub(super) diss_col: Vec<f64>,
    /// Dissipation of each link in the last step, J.
    pub(super) diss_link: Vec<f64>,
    // History terms valid for the table, bins and scales in force.
    pub(super) hc: Vec<f64>,
    pub(super) hl: Vec<f64>,
    pub(super) kc: Vec<f64>,
    pub(super) kl: Vec<f64>,
    /// Whether `kc` or `kl` was written since the last step's first
    /// (full) sweep: every writer sets it, so that sweep makes q anew
    /// (see [`super::tridiag::Rows::stiffness_stands`]), and the step's
    /// contact guess then takes the overlap's extrapolation too (a guess:
    /// the numbers do not depend on it).
    pub(super) stiffness_changed: bool,
    /// The step's scratch and what it keeps between steps.
    pub(super) ws: Workspace,
    /// 1 / c_i of the stateful column arms, 1/(N/m): the energy weights of
    /// a pending ramp's scaling in the passes (`ArmPass::block`).
    pub(super) inv_c: Vec<f64>,
    /// `inv_c` in the precision the passes update the arms in, each value
    /// eight times over (`GROUP`): the passes' operands, one per lane of a
    /// group (no broadcast per arm).
    pub(super) inv_c_wide: Vec<ArmCoef>,
    /// Each column's total force after the last step (or rescale), N:
    /// what a ramp scales the rim force from without reading the arms.
    pub(super) col_total: Vec<f64>,
    /// Whether `col_total` holds the current forces.
    pub(super) col_total_valid: bool,
    /// A Kraus ramp's scaling that the next step's arm passes apply (see
    /// [`Chain::ramp_rescale`]): per column and per link the ratio r and
    /// the softening weight (1 - r) / (2 s_old) (a link's also over
    /// `ChainModel::link_ratio`) of its arms' energy sum f^2 / c.
    pub(super) ramp: PendingRamp,
}

/// The arm-force scaling of a Kraus ramp step, applied by the next step's
/// arm passes as they load the forces (no pass of its own over the arm
/// state). Ratio 1 and weight 0 where nothing scales.
#[derive(Debug, Clone, Default)]
pub(super) struct PendingRamp {
    /// Whether the arm forces still wait for these ratios.
    pub(super) pending: bool,
    pub(super) r_col: Vec<f64>,
    pub(super) k_col: Vec<f64>,
    pub(super) r_link: Vec<f64>,
    pub(super) k_link: Vec<f64>,
}

/// The step's workspace: the system's rows and their factorisation kept
/// across solves, the heights before the last step, the contact changes
/// and sweep windows (room for every row, so the step never allocates).
#[derive(Debug, Clone)]
pub(super) struct Workspace {
    pub(super) diag: Vec<f64>,
    pub(super) rhs: Vec<f64>,
    pub(super) cp: Vec<f64>,
    pub(super) p: Vec<f64>,
    pub(super) q: Vec<f64>,
    pub(super) y_new: Vec<f64>,
    pub(super) w_prev: Vec<f64>,
    pub(super) fc_prev: Vec<f64>,
    pub(super) mass_rhs: Vec<f64>,
    pub(super) inv: Vec<f64>,
    pub(super) dprev: Vec<f64>,
    pub(super) pf: Vec<f64>,
    pub(super) qf: Vec<f64>,
    pub(super) kp_block: Vec<f64>,
    pub(super) kq_block: Vec<f64>,
    pub(super) dirty_p: Vec<bool>,
    pub(super) dirty_q: Vec<bool>,
    pub(super) changes: Vec<usize>,
    /// The columns (`false`) and links (`true`) whose temperature bin moved
    /// at the last temperature update (room for every one).
    pub(super) moved: Vec<(bool, u32)>,
    pub(super) windows: Windows,
    pub(super) has_previous: bool,
    /// The stiffnesses the last full sweep saw, to check
    /// [`Chain::stiffness_changed`] against (debug builds).
    #[cfg(debug_assertions)]
    pub(super) seen: (Vec<f64>, Vec<f64>),
}

/// A Kraus ramp's new scales (MODEL.md 2.3), ERE by ERE `from + (to -
/// from) part`: the scales at the window's start, their targets, and the
/// fraction of the window done (0 to 1). Read where the ramp step loads
/// them, so no array of the step's scales is written first.
#[derive(Debug, Clone, Copy)]
pub struct RampScales<'a> {
    /// Scales at the ramp's start, one per ERE (dimensionless).
    pub from: &'a [f64],
    /// Scales at its end, one per ERE (dimensionless).
    pub to: &'a [f64],
    /// Fraction of the ramp done, 0 to 1.
    pub part: f64,
}

impl RampScales<'_> {
    /// The same scales everywhere along the ramp: `scales` itself (the
    /// penetration's rescale to the scales of its strain so far, and the
    /// tests' way to ramp to given scales).
    pub(crate) fn fixed(scales: &[f64]) -> RampScales<'_> {
        RampScales {
            from: scales,
            to: scales,
            part: 0.0,
        }
    }

    /// ERE j's scale.
    #[inline(always)]
    pub fn at(&self, j: usize) -> f64 {
        self.from[j] + (self.to[j] - self.from[j]) * self.part
    }
}

impl Chain {
    /// Arms lumped as pure dampers.
    pub fn fast(&self) -> usize {
        self.fast
    }

    /// Arms lumped as slow.
    pub fn slow(&self) -> usize {
        self.slow
    }

    /// Reduced time since rest that the slow lump has run, s (see
    /// [`super::arm::SLOW_XI`]).
    pub fn reduced_time_s(&self) -> f64 {
        self.xi
    }

    /// The contact active set, one flag per node.
    pub fn active(&self) -> &[bool] {
        &self.active
    }

    /// A chain at rest with its nodes at height `y0_m` (the rim L0 above):
    /// no compression, arms relaxed, all at `t0_k`.
    pub fn new(model: &ChainModel, y0_m: f64, t0_k: f64) -> Chain {
        let rim_m = y0_m + model.l0_m;
        let n = model.n;
        let na = model.arms();
        let stride = na;
        let nl = n.saturating_sub(1);
        Chain {
            n,
            na,
            fast: 0,
            slow: 0,
            stride,
            w_col: vec![0.0; n],
            w_link: vec![0.0; nl],
            fast_sums: [0.0; 4],
            g_col: vec![0.0; n],
            g_link: vec![0.0; nl],
            slow_sums: [SlowSums::default(); 2],
            xi: 0.0,
            bin_hot: 0,
            y: vec![y0_m; n],
            u: vec![0.0; n],
            rim: rim_m,
            u_min: vec![0.0; n],
            u_max: vec![0.0; n],
            track_range: false,
            f_col: vec![0.0; state_len(n, stride)],
            f_link: vec![0.0; state_len(nl, stride)],
            vel: vec![0.0; n],
            acc: vec![0.0; n],
            f_int: vec![0.0; n],
            scale: vec![1.0; n],
            link_s: vec![1.0; nl],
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
            ws: Workspace {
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
                dirty_p: vec![false; n.div_ceil(SUM_BLOCK)],
                dirty_q: vec![false; n.div_ceil(SUM_BLOCK)],
                // Room for every row up front: the step never allocates.
                changes: Vec::with_capacity(n),
                moved: Vec::with_capacity(2 * n),
                windows: Windows::with_capacity(n),
                has_previous: false,
                #[cfg(debug_assertions)]
                seen: (vec![0.0; n], vec![0.0; nl]),
            },
            stiffness_changed: true,
            inv_c: model.inv_c_arm.clone(),
            inv_c_wide: group_times(&model.inv_c_arm),
            col_total: vec![0.0; n],
            col_total_valid: false,
            ramp: PendingRamp {
                pending: false,
                r_col: vec![1.0; n],
                k_col: vec![0.0; n],
                r_link: vec![1.0; nl],
                k_link: vec![0.0; nl],
            },
        }
    }

    /// Force of column arm `i` (model order) of ERE `j`, N.
    pub fn column_arm_force(&self, model: &ChainModel, j: usize, i: usize) -> f64 {
        if i < self.fast {
            model.c_arm[i] * model.tau_ref_s[i] * self.w_col[j]
        } else if i >= self.na - self.slow {
            self.scale[j] * model.c_arm[i] * (self.u[j] - self.g_col[j] / model.tau_ref_s[i])
        } else {
            f64::from(self.f_col[slot(self.stride, j, i - self.fast)])
        }
    }

    /// Force of link arm `i` of link `j`, N.
    pub fn link_arm_force(&self, model: &ChainModel, j: usize, i: usize) -> f64 {
        if i < self.fast {
            model.ck_arm[i] * model.tau_ref_s[i] * self.w_link[j]
        } else if i >= self.na - self.slow {
            let tau = model.tau_ref_s[i];
            self.link_s[j] * model.ck_arm[i] * (self.stretch(j) - self.g_link[j] / tau)
        } else {
            f64::from(self.f_link[slot(self.stride, j, i - self.fast)])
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

    /// Moves to the layout of `table`: its fast arms lumped as pure
    /// dampers, its slow ones as slow arms. Arms that stop being lumped get
    /// their forces back as state; arms can start being lumped only at rest
    /// (no arm force, no compression: a fast lump holds forces of one fixed
    /// shape, and a slow one's series starts from rest). The history terms
    /// are to be refreshed for `table` afterwards.
    pub fn relayout(&mut self, model: &ChainModel, table: &ArmTable) {
        debug_assert!(!self.ramp.pending, "a ramp is settled by a step first");
        let (fast, slow) = (table.fast(), table.slow());
        if fast == self.fast && slow == self.slow {
            return;
        }
        let (na, nl) = (self.na, self.n.saturating_sub(1));
        let at_rest = self.f_col.iter().chain(&self.f_link).all(|&f| f == 0.0)
            && self.w_col.iter().chain(&self.w_link).all(|&w| w == 0.0)
            && self.g_col.iter().chain(&self.g_link).all(|&g| g == 0.0)
            && self.u.iter().all(|&u| u == 0.0)
            && (0..nl).all(|j| self.stretch(j) == 0.0);
        assert!(
            (fast <= self.fast && slow <= self.slow) || at_rest,
            "arms can start being lumped only at rest"
        );
        let col = self.column_arm_forces(model);
        let link = self.link_arm_forces(model);
        let stride = na - fast - slow;
        self.f_col = vec![0.0; state_len(self.n, stride)];
        self.f_link = vec![0.0; state_len(nl, stride)];
        for j in 0..self.n {
            for i in 0..stride {
                self.f_col[slot(stride, j, i)] = col[j * na + fast + i] as ArmForce;
            }
        }
        for j in 0..nl {
            for i in 0..stride {
                self.f_link[slot(stride, j, i)] = link[j * na + fast + i] as ArmForce;
            }
        }
        if slow == 0 || at_rest {
            self.g_col.fill(0.0);
            self.g_link.fill(0.0);
            self.xi = 0.0;
        }
        self.fast = fast;
        self.slow = slow;
        self.stride = stride;
        self.fast_sums = model.fast_sums(fast);
        self.slow_sums = model.slow_sums(slow).map(SlowSums::new);
        self.inv_c = model.inv_c_arm[fast..na - slow].to_vec();
        self.inv_c_wide = group_times(&self.inv_c);
        self.col_total_valid = false;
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
        debug_assert!(!self.ramp.pending, "a ramp is settled by a step first");
        for j in 0..self.n {
            self.refresh_column(model, table, j);
        }
        for j in 0..self.n.saturating_sub(1) {
            self.refresh_link(model, table, j);
        }
    }

    /// History and stiffness of column j: f_col^(n+1) = kc u^(n+1) + hc.
    pub fn refresh_column(&mut self, model: &ChainModel, table: &ArmTable, j: usize) {
        self.column_terms(model, table, j);
        self.stiffness_changed = true;
    }

    /// History and stiffness of link j: g^(n+1) = kl d^(n+1) + hl.
    pub fn refresh_link(&mut self, model: &ChainModel, table: &ArmTable, j: usize) {
        self.link_terms(model, table, j);
        self.stiffness_changed = true;
    }

    /// [`Chain::refresh_column`] but for the word that kc changed (which
    /// a caller refreshing many sets once).
    #[inline]
    fn column_terms(&mut self, model: &ChainModel, table: &ArmTable, j: usize) {
        let row = table.row(self.bin_col[j]);
        let s = self.scale[j];
        let f = &self.f_col[block_at(self.stride, j)..];
        // The pure dampers keep no memory.
        let h = row.column.dot_a(f, GROUP);
        let b1 = self.slow_sums[0].b[1];
        self.hc[j] = h - s * row.column_memory * self.u[j] - s * b1 * self.g_col[j];
        self.kc[j] = s * (model.c0 + row.column_stiffness);
    }

    /// [`Chain::refresh_link`] but for the word that kl changed.
    #[inline]
    fn link_terms(&mut self, model: &ChainModel, table: &ArmTable, j: usize) {
        let row = table.row(self.bin_link[j]);
        let s = self.link_scale(j);
        let g = &self.f_link[block_at(self.stride, j)..];
        let h = row.column.dot_a(g, GROUP);
        let b1 = self.slow_sums[1].b[1];
        self.hl[j] = h - s * row.link_memory * self.stretch(j) - s * b1 * self.g_link[j];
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
        let f: f64 =
            block(&self.f_col, self.stride, j).sum::<f64>() + self.w_col[j] * self.fast_sums[0];
        let (s, u) = (self.scale[j], self.u[j]);
        s * model.c0 * u + f + self.slow_sums[0].force(s, u, self.g_col[j])
    }

    /// Net internal force per node, f_col - (g_j - g_(j-1)) - f_contact (inertia's history).
    pub fn update_internal_forces(&mut self, model: &ChainModel) {
        let n = self.n;
        let lanes = self.stride;
        for j in 0..n {
            let f: f64 =
                block(&self.f_col, lanes, j).sum::<f64>() + self.w_col[j] * self.fast_sums[0];
            let (s, u) = (self.scale[j], self.u[j]);
            let slow = self.slow_sums[0].force(s, u, self.g_col[j]);
            self.f_int[j] = s * model.c0 * u + f + slow - self.fc[j];
        }
        for j in 0..n.saturating_sub(1) {
            let s = self.link_scale(j);
            let g: f64 = block(&self.f_link, lanes, j).sum::<f64>()
                + self.w_link[j] * self.fast_sums[2]
                + s * model.ck0 * self.stretch(j)
                + self.slow_sums[1].force(s, self.stretch(j), self.g_link[j]);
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
            for (f, c) in
                block(&self.f_col, lanes, j).zip(&model.c_arm[self.fast..self.na - self.slow])
            {
                e += 0.5 * f * f / (s * c);
            }
            // Fast arms: sum (c_i tau_i W)^2 / (2 s c_i).
            e += 0.5 * self.w_col[j] * self.w_col[j] * self.fast_sums[1] / s;
            e += self.slow_sums[0].energy(s, self.u[j], self.g_col[j]);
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
            for (g, c) in
                block(&self.f_link, lanes, j).zip(&model.ck_arm[self.fast..self.na - self.slow])
            {
                e += 0.5 * g * g / (s * c);
            }
            e += 0.5 * self.w_link[j] * self.w_link[j] * self.fast_sums[3] / s;
            e += self.slow_sums[1].energy(s, d, self.g_link[j]);
        }
        e
    }

    /// Scales column j's arm forces and lumped factor by `r` at fixed
    /// displacements (its scale was `old`; the arm forces times r in the
    /// arms' precision, [`ArmCoef`], as the passes scale a pending ramp's,
    /// so a ramp settled, left to the step or made at once stores the same
    /// forces); returns the softening work
    /// (1 - r) E_s of its springs, J (E_s: equilibrium spring, arms and
    /// lumped arms, the energy that becomes r E_s).
    #[inline]
    fn scale_column(&mut self, model: &ChainModel, j: usize, old: f64, r: f64) -> f64 {
        let lanes = self.stride;
        let inv_c = &self.inv_c[..self.stride];
        let mut arms = 0.0;
        for (f, ic) in block_mut(&mut self.f_col, lanes, j).zip(inv_c) {
            let stored = f64::from(*f);
            arms += stored * stored * ic;
            *f *= r as ArmCoef;
        }
        let w = self.w_col[j];
        let e = 0.5 * old * model.c0 * self.u[j] * self.u[j]
            + 0.5 * (arms + w * w * self.fast_sums[1]) / old
            + self.slow_sums[0].energy(old, self.u[j], self.g_col[j]);
        self.w_col[j] *= r;
        (1.0 - r) * e
    }

    /// Moves link l to the mean scale of its two EREs (their new scales
    /// set), scaling its forces at fixed stretch by the ratio r of the
    /// scales; returns the softening work (1 - r) E_s of its springs, J.
    #[inline]
    fn scale_link(&mut self, model: &ChainModel, l: usize) -> f64 {
        let old_link = self.link_s[l];
        let inv_old = 1.0 / old_link;
        self.link_s[l] = self.link_scale(l);
        let r = ratio(self.link_s[l], old_link, inv_old);
        if r == 1.0 {
            return 0.0;
        }
        let lanes = self.stride;
        let inv_c = &self.inv_c[..self.stride];
        let mut arms = 0.0;
        for (g, ic) in block_mut(&mut self.f_link, lanes, l).zip(inv_c) {
            let stored = f64::from(*g);
            arms += stored * stored * ic;
            *g *= r as ArmCoef;
        }
        let soft = if model.has_links() {
            let (d, w) = (self.stretch(l), self.w_link[l]);
            // The link springs are link_ratio times the column's.
            let e = 0.5 * old_link * model.ck0 * d * d
                + 0.5 * (arms / model.link_ratio + w * w * self.fast_sums[3]) / old_link
                + self.slow_sums[1].energy(old_link, d, self.g_link[l]);
            (1.0 - r) * e
        } else {
            0.0
        };
        self.w_link[l] *= r;
        soft
    }

    /// The friction module's ramp step (MODEL.md 2.3: [`Chain::rescale`]
    /// to the scales `new_scale` makes, followed by
    /// [`Chain::refresh_history`], every step of a ramped
    /// window), in O(1) per column and link: scales, stiffnesses, history
    /// terms, lumped factors and the rim force are scaled now (a block's
    /// history h - s k u and stiffness s (c0 + k) are linear in its forces
    /// and scale, so they become r times themselves), the arm forces by the next step's arm
    /// passes as they load them, which also sum the energy of the scaled
    /// arm springs for the softening work. Returns the softening work of
    /// the equilibrium springs and lumped arms, J; the step's
    /// [`StepOutcome::softening`](super::step::StepOutcome) adds the arms'.
    /// With inertia the scaling is settled at once (its internal forces
    /// need the scaled forces) and the whole softening work returned.
    /// [`Chain::settle_ramp`] applies a pending scaling without a step.
    pub fn ramp_rescale(&mut self, model: &ChainModel, new_scale: RampScales<'_>) -> f64 {
        debug_assert!(!self.ramp.pending, "a ramp is settled by a step first");
        // The ramp scales kc and kl.
        self.stiffness_changed = true;
        if !self.col_total_valid {
            for j in 0..self.n {
                self.col_total[j] = self.column_force(model, j);
            }
            self.col_total_valid = true;
        }
        #[cfg(target_arch = "x86_64")]
        let (soft, rf) = if super::passes::simd() {
            // SAFETY: AVX is present.
            unsafe { self.ramp_lanes_avx(model, new_scale) }
        } else {
            self.ramp_lanes(model, new_scale)
        };
        #[cfg(not(target_arch = "x86_64"))]
        let (soft, rf) = self.ramp_lanes(model, new_scale);
        self.rim_force = rf;
        self.ramp.pending = true;
        if model.mass_kg > 0.0 {
            let arms = self.settle_ramp();
            self.update_internal_forces(model);
            return soft + arms;
        }
        soft
    }

    /// [`Chain::ramp_lanes`] in AVX registers, four columns and then four
    /// links to a register, bitwise its numbers: each lane the same
    /// operations in the same order (no fused multiply-add), the partial
    /// sums per lane the same; the last columns and links that fill no
    /// register run its per-lane code.
    ///
    /// # Safety
    /// The CPU must have AVX.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx")]
    unsafe fn ramp_lanes_avx(&mut self, model: &ChainModel, new: RampScales<'_>) -> (f64, f64) {
        use std::arch::x86_64::*;
        let (n, nl) = (self.n, self.n.saturating_sub(1));
        // The unchecked loads below read them up to n: a shorter one panics here.
        let (from, to) = (&new.from[..n], &new.to[..n]);
        let (c0, ck0) = (model.c0, model.ck0);
        let (fs1, fs3) = (self.fast_sums[1], self.fast_sums[3]);
        let (links, half_inv_ratio) = (model.has_links(), 0.5 / model.link_ratio);
        let [slow_col, slow_link] = self.slow_sums;
        let (whole, whole_l) = (n - n % LANES, nl - nl % LANES);
        let (mut soft, mut rf) = ([0.0f64; LANES], [0.0f64; LANES]);
        // SAFETY: AVX is present (the caller's contract); every load and
        // store is of four values at j..j + 4 <= whole <= n (links: at
        // l..l + 4 <= whole_l <= nl, and scales and heights at l + 1..l + 5
        // <= n), of arrays of n (links nl) values, unaligned.
        unsafe {
            let ld = |a: &[f64], j: usize| _mm256_loadu_pd(a.as_ptr().add(j));
            let st =
                |a: &mut [f64], j: usize, v: __m256d| _mm256_storeu_pd(a.as_mut_ptr().add(j), v);
            let set = _mm256_set1_pd;
            let (half, one, two) = (set(0.5), set(1.0), set(2.0));
            // Kraus's ratio new x (1 / old), exactly 1 where the scale stays.
            let ratio = |new: __m256d, old: __m256d, inv_old: __m256d| {
                let same = _mm256_cmp_pd::<_CMP_EQ_OQ>(new, old);
                _mm256_blendv_pd(_mm256_mul_pd(new, inv_old), one, same)
            };
            // `SlowSums::energy`, the same operations.
            let energy = |sl: &SlowSums, s: __m256d, u: __m256d, g: __m256d| {
                let lin = _mm256_sub_pd(
                    _mm256_mul_pd(set(sl.b[0]), u),
                    _mm256_mul_pd(_mm256_mul_pd(two, set(sl.b[1])), g),
                );
                let q = _mm256_add_pd(
                    _mm256_mul_pd(u, lin),
                    _mm256_mul_pd(set(sl.b[2]), _mm256_mul_pd(g, g)),
                );
                _mm256_mul_pd(_mm256_mul_pd(half, s), q)
            };
            // A column's or link's springs' energy at scale `old`: its
            // equilibrium spring k0 at stretch x, the lumped fast arms (W,
            // their sum fs) and the slow ones (integral g), the per-lane
            // code's operations.
            #[allow(clippy::too_many_arguments)]
            let springs = |old: __m256d,
                           inv_old: __m256d,
                           k0: __m256d,
                           x: __m256d,
                           w: __m256d,
                           fs: __m256d,
                           sl: &SlowSums,
                           g: __m256d| {
                let spring = _mm256_mul_pd(
                    _mm256_mul_pd(_mm256_mul_pd(_mm256_mul_pd(half, old), k0), x),
                    x,
                );
                let lumped = _mm256_mul_pd(
                    _mm256_mul_pd(half, _mm256_mul_pd(_mm256_mul_pd(w, w), fs)),
                    inv_old,
                );
                _mm256_add_pd(_mm256_add_pd(spring, lumped), energy(sl, old, x, g))
            };
            let (mut v_soft, mut v_rf) = (_mm256_setzero_pd(), _mm256_setzero_pd());
            let (vc0, vfs1, vpart) = (set(c0), set(fs1), set(new.part));
            for j in (0..whole).step_by(LANES) {
                let old = ld(&self.scale, j);
                let inv_old = _mm256_div_pd(one, old);
                // `RampScales::at`'s operations.
                let (a, b) = (ld(from, j), ld(to, j));
                let ns = _mm256_add_pd(a, _mm256_mul_pd(_mm256_sub_pd(b, a), vpart));
                let r = ratio(ns, old, inv_old);
                let (u, w) = (ld(&self.u, j), ld(&self.w_col, j));
                let e = springs(old, inv_old, vc0, u, w, vfs1, &slow_col, ld(&self.g_col, j));
                let one_r = _mm256_sub_pd(one, r);
                v_soft = _mm256_add_pd(v_soft, _mm256_mul_pd(one_r, e));
                st(&mut self.ramp.r_col, j, r);
                st(
                    &mut self.ramp.k_col,
                    j,
                    _mm256_mul_pd(_mm256_mul_pd(one_r, half), inv_old),
                );
                st(&mut self.w_col, j, _mm256_mul_pd(w, r));
                let x = _mm256_mul_pd(ld(&self.hc, j), r);
                st(&mut self.hc, j, x);
                let x = _mm256_mul_pd(ld(&self.kc, j), r);
                st(&mut self.kc, j, x);
                let total = _mm256_mul_pd(ld(&self.col_total, j), r);
                st(&mut self.col_total, j, total);
                v_rf = _mm256_add_pd(v_rf, total);
                st(&mut self.scale, j, ns);
            }
            _mm256_storeu_pd(soft.as_mut_ptr(), v_soft);
            _mm256_storeu_pd(rf.as_mut_ptr(), v_rf);
            // The last columns, then the links' sums on the columns' lanes,
            // in the per-lane code's order.
            self.ramp_columns(model, new, whole, &mut soft, &mut rf);
            let mut v_soft = _mm256_loadu_pd(soft.as_ptr());
            let (vck0, vfs3, vhir) = (set(ck0), set(fs3), set(half_inv_ratio));
            for l in (0..whole_l).step_by(LANES) {
                let old = ld(&self.link_s, l);
                let inv_old = _mm256_div_pd(one, old);
                let new = _mm256_mul_pd(
                    half,
                    _mm256_add_pd(ld(&self.scale, l), ld(&self.scale, l + 1)),
                );
                let r = ratio(new, old, inv_old);
                let (d, w) = (
                    _mm256_sub_pd(ld(&self.y, l + 1), ld(&self.y, l)),
                    ld(&self.w_link, l),
                );
                let one_r = _mm256_sub_pd(one, r);
                if links {
                    let g = ld(&self.g_link, l);
                    let e = springs(old, inv_old, vck0, d, w, vfs3, &slow_link, g);
                    v_soft = _mm256_add_pd(v_soft, _mm256_mul_pd(one_r, e));
                    st(
                        &mut self.ramp.k_link,
                        l,
                        _mm256_mul_pd(_mm256_mul_pd(one_r, vhir), inv_old),
                    );
                } else {
                    st(&mut self.ramp.k_link, l, _mm256_setzero_pd());
                }
                st(&mut self.ramp.r_link, l, r);
                st(&mut self.w_link, l, _mm256_mul_pd(w, r));
                let x = _mm256_mul_pd(ld(&self.hl, l), r);
                st(&mut self.hl, l, x);
                let x = _mm256_mul_pd(ld(&self.kl, l), r);
                st(&mut self.kl, l, x);
                st(&mut self.link_s, l, new);
            }
            _mm256_storeu_pd(soft.as_mut_ptr(), v_soft);
            self.ramp_links(model, whole_l, &mut soft);
        }
        let sum = |v: [f64; LANES]| (v[0] + v[1]) + (v[2] + v[3]);
        (sum(soft), sum(rf))
    }

    /// The O(1) work of [`Chain::ramp_rescale`]: (the softening work of the
    /// equilibrium springs and lumped arms J, the rim force N). Columns,
    /// then links (each link's EREs have their new scales by then), four
    /// at a time in lanes with a partial sum per lane, so the compiler
    /// vectorises them; branch-free, one division per column and per link
    /// (the old scale's reciprocal, which the ratio multiplies by). No
    /// reciprocal is stored: the arm passes divide for theirs, the same
    /// correctly rounded 1 / s, so there are two arrays fewer to stream
    /// every step and to keep in step with the scales. A block whose scale
    /// stays gets r = 1 and weight 0, which change nothing.
    fn ramp_lanes(&mut self, model: &ChainModel, new: RampScales<'_>) -> (f64, f64) {
        let (mut soft, mut rf) = ([0.0f64; LANES], [0.0f64; LANES]);
        self.ramp_columns(model, new, 0, &mut soft, &mut rf);
        self.ramp_links(model, 0, &mut soft);
        let sum = |v: [f64; LANES]| (v[0] + v[1]) + (v[2] + v[3]);
        (sum(soft), sum(rf))
    }

    /// [`Chain::ramp_lanes`]'s columns from `from` (a multiple of four) on,
    /// column j's softening and total force added to lane j % 4 of `soft`
    /// and `rf`.
    #[inline(always)]
    fn ramp_columns(
        &mut self,
        model: &ChainModel,
        new: RampScales<'_>,
        from: usize,
        soft: &mut [f64; LANES],
        rf: &mut [f64; LANES],
    ) {
        let n = self.n;
        let c0 = model.c0;
        let fs1 = self.fast_sums[1];
        let slow_col = self.slow_sums[0];
        {
            // Every array cut to whole groups of four up front: no index
            // check inside a group (but the ramp's scales, read through
            // `RampScales::at`: this is the portable code and the AVX
            // build's last n % 4 columns).
            let sc = &mut self.scale[..n];
            let (u, g, w) = (&self.u[..n], &self.g_col[..n], &mut self.w_col[..n]);
            let (hc, kc, total) = (
                &mut self.hc[..n],
                &mut self.kc[..n],
                &mut self.col_total[..n],
            );
            let (rr, kk) = (&mut self.ramp.r_col[..n], &mut self.ramp.k_col[..n]);
            // A macro, not a closure: a closure is not inlined into the
            // AVX build (nor vectorised there). Over four EREs it works on
            // slices of four, so no index is checked in the group.
            macro_rules! col {
                ($ns:expr, $sc:expr, $u:expr, $g:expr, $w:expr, $hc:expr,
                 $kc:expr, $total:expr, $rr:expr, $kk:expr, $j:expr, $l:expr) => {{
                    let (j, l): (usize, usize) = ($j, $l);
                    let ns: f64 = $ns;
                    let old = $sc[j];
                    let inv_old = 1.0 / old;
                    let r = ratio(ns, old, inv_old);
                    let (uj, wj) = ($u[j], $w[j]);
                    let e = 0.5 * old * c0 * uj * uj
                        + 0.5 * (wj * wj * fs1) * inv_old
                        + slow_col.energy(old, uj, $g[j]);
                    soft[l] += (1.0 - r) * e;
                    $rr[j] = r;
                    $kk[j] = (1.0 - r) * 0.5 * inv_old;
                    $w[j] = wj * r;
                    $hc[j] *= r;
                    $kc[j] *= r;
                    $total[j] *= r;
                    rf[l] += $total[j];
                    $sc[j] = ns;
                }};
            }
            let whole = n - n % LANES;
            for j in (from..whole).step_by(LANES) {
                let q = j..j + LANES;
                let sc4 = &mut sc[q.clone()];
                let (u4, g4, w4) = (&u[q.clone()], &g[q.clone()], &mut w[q.clone()]);
                let (hc4, kc4, t4) = (
                    &mut hc[q.clone()],
                    &mut kc[q.clone()],
                    &mut total[q.clone()],
                );
                let (rr4, kk4) = (&mut rr[q.clone()], &mut kk[q]);
                for l in 0..LANES {
                    col!(new.at(j + l), sc4, u4, g4, w4, hc4, kc4, t4, rr4, kk4, l, l);
                }
            }
            for j in whole.max(from)..n {
                col!(new.at(j), sc, u, g, w, hc, kc, total, rr, kk, j, j - whole);
            }
        }
    }

    /// [`Chain::ramp_lanes`]'s links from `from` (a multiple of four) on,
    /// link l's softening added to lane l % 4 of `soft` (every column has
    /// its new scale).
    #[inline(always)]
    fn ramp_links(&mut self, model: &ChainModel, from: usize, soft: &mut [f64; LANES]) {
        let (n, nl) = (self.n, self.n.saturating_sub(1));
        let ck0 = model.ck0;
        let fs3 = self.fast_sums[3];
        let (links, half_inv_ratio) = (model.has_links(), 0.5 / model.link_ratio);
        let slow_link = self.slow_sums[1];
        {
            let sc = &self.scale[..n];
            let ls = &mut self.link_s[..nl];
            let (y, g, w) = (&self.y[..n], &self.g_link[..nl], &mut self.w_link[..nl]);
            let (hl, kl) = (&mut self.hl[..nl], &mut self.kl[..nl]);
            let (rr, kk) = (&mut self.ramp.r_link[..nl], &mut self.ramp.k_link[..nl]);
            macro_rules! link {
                ($sc:expr, $ls:expr, $y:expr, $g:expr, $w:expr, $hl:expr,
                 $kl:expr, $rr:expr, $kk:expr, $l:expr, $lane:expr) => {{
                    let (l, lane): (usize, usize) = ($l, $lane);
                    let old = $ls[l];
                    let inv_old = 1.0 / old;
                    let new = 0.5 * ($sc[l] + $sc[l + 1]);
                    let r = ratio(new, old, inv_old);
                    let (d, wl) = ($y[l + 1] - $y[l], $w[l]);
                    if links {
                        let e = 0.5 * old * ck0 * d * d
                            + 0.5 * (wl * wl * fs3) * inv_old
                            + slow_link.energy(old, d, $g[l]);
                        soft[lane] += (1.0 - r) * e;
                        $kk[l] = (1.0 - r) * half_inv_ratio * inv_old;
                    } else {
                        $kk[l] = 0.0;
                    }
                    $rr[l] = r;
                    $w[l] = wl * r;
                    $hl[l] *= r;
                    $kl[l] *= r;
                    $ls[l] = new;
                }};
            }
            let whole = nl - nl % LANES;
            for l in (from..whole).step_by(LANES) {
                let q = l..l + LANES;
                // The link's two EREs: one more scale and height.
                let (sc5, y5) = (&sc[l..l + LANES + 1], &y[l..l + LANES + 1]);
                let (ls4, g4) = (&mut ls[q.clone()], &g[q.clone()]);
                let (w4, hl4, kl4) = (&mut w[q.clone()], &mut hl[q.clone()], &mut kl[q.clone()]);
                let (rr4, kk4) = (&mut rr[q.clone()], &mut kk[q]);
                for lane in 0..LANES {
                    link!(sc5, ls4, y5, g4, w4, hl4, kl4, rr4, kk4, lane, lane);
                }
            }
            for l in whole.max(from)..nl {
                link!(sc, ls, y, g, w, hl, kl, rr, kk, l, l - whole);
            }
        }
    }

    /// Applies a pending ramp's scaling to the arm forces now, as the next
    /// step's arm passes would, but stored: each f times r rounded to the
    /// arms' precision ([`ArmCoef`]), the product rounded to it, as the
    /// passes make it (the history terms, which the ramp scaled by r in
    /// f64, then differ from a refresh by at most that rounding of the
    /// forces they sum). Returns
    /// the arm springs' softening work, J (the part [`Chain::ramp_rescale`]
    /// left to the step). 0 and no change without a pending ramp.
    pub fn settle_ramp(&mut self) -> f64 {
        if !self.ramp.pending {
            return 0.0;
        }
        let lanes = self.stride;
        let inv_c = &self.inv_c[..lanes];
        let mut soft = 0.0;
        for j in 0..self.n {
            let (r, k) = (self.ramp.r_col[j], self.ramp.k_col[j]);
            let mut e = 0.0;
            for (f, ic) in block_mut(&mut self.f_col, lanes, j).zip(inv_c) {
                let stored = f64::from(*f);
                e += stored * stored * ic;
                *f *= r as ArmCoef;
            }
            soft += k * e;
        }
        for l in 0..self.n.saturating_sub(1) {
            let (r, k) = (self.ramp.r_link[l], self.ramp.k_link[l]);
            let mut e = 0.0;
            for (g, ic) in block_mut(&mut self.f_link, lanes, l).zip(inv_c) {
                let stored = f64::from(*g);
                e += stored * stored * ic;
                *g *= r as ArmCoef;
            }
            soft += k * e;
        }
        self.ramp.pending = false;
        soft
    }

    /// Sets new Kraus scales s'_j (MODEL.md 2.3) at fixed displacements:
    /// column compressions, inner states, node heights and rim stay; forces
    /// scale with their springs (a link's with the mean of its two EREs').
    /// Returns the softening work W = sum (1 - r) E_s, J: r the new over the
    /// old scale, E_s the energy of the springs it scales just before (the
    /// stored energy falls by W). History terms must be refreshed afterwards.
    /// One pass: ERE j's forces, then link j - 1's (both its EREs have
    /// their new scales by then). The general method, arm by arm, that
    /// the runs' O(1) rescale ([`Chain::ramp_rescale`]) is tested against.
    pub fn rescale(&mut self, model: &ChainModel, new_scale: &[f64]) -> f64 {
        debug_assert!(!self.ramp.pending, "a ramp is settled by a step first");
        let mut rf = 0.0;
        let mut soft = 0.0;
        for j in 0..self.n {
            let old = self.scale[j];
            let r = ratio(new_scale[j], old, 1.0 / old);
            if r != 1.0 {
                soft += self.scale_column(model, j, old, r);
            }
            self.scale[j] = new_scale[j];
            if j > 0 {
                let l = j - 1;
                soft += self.scale_link(model, l);
            }
            let total = self.column_force(model, j);
            self.col_total[j] = total;
            rf += total;
        }
        self.rim_force = rf;
        self.col_total_valid = true;
        if model.mass_kg > 0.0 {
            self.update_internal_forces(model);
        }
        soft
    }
}

/// The ratio r = new / old of a Kraus rescale, as new x (1 / old) (the
/// callers divide for 1 / old once: it weighs the old springs' energies
/// too), and exactly 1 for a scale that stays (x (1 / x) need not round
/// to 1).
#[inline(always)]
fn ratio(new: f64, old: f64, inv_old: f64) -> f64 {
    if new == old {
        1.0
    } else {
        new * inv_old
    }
}

/// Block j's `stride` arm forces in an arm-state array laid out by
/// [`slot`], in arm order.
#[inline]
fn block(f: &[ArmForce], stride: usize, j: usize) -> impl Iterator<Item = f64> + '_ {
    f[block_at(stride, j)..]
        .iter()
        .step_by(GROUP)
        .take(stride)
        .map(|&f| f64::from(f))
}

/// [`block`], to change them.
#[inline]
fn block_mut(f: &mut [ArmForce], stride: usize, j: usize) -> impl Iterator<Item = &mut ArmForce> {
    f[block_at(stride, j)..]
        .iter_mut()
        .step_by(GROUP)
        .take(stride)
}

#[cfg(test)]
mod tests;
