//! The general method: one step of the chain as the paper's full assembled
//! system (Fig. 4), every ERE's arm forces, node height and node velocity
//! plus the rim as unknowns, solved by faer's sparse LU (symbolic
//! factorisation once, numeric per step).
//!
//! It exists to prove the structured step ([`super::step`]) right and
//! to measure what the structure buys; the solver itself never uses it.

use super::integrator::GenAlpha;
use super::model::ChainModel;
use super::state::Chain;
use super::step::RimDrive;
use super::table::ArmTable;
use faer::linalg::solvers::Solve;
use faer::sparse::linalg::solvers::{Lu, SymbolicLu};
use faer::sparse::{Argsort, Pair, SparseColMat, SymbolicSparseColMat};
use faer::Mat;

/// The new state one full-system step produces.
#[derive(Debug, Clone, PartialEq)]
pub struct FullSolution {
    /// Node heights, m.
    pub y: Vec<f64>,
    /// Node velocities, m/s.
    pub vel: Vec<f64>,
    /// Column arm forces, N (row-major by ERE).
    pub f_col: Vec<f64>,
    /// Link arm forces, N (row-major by link).
    pub f_link: Vec<f64>,
    /// Rim height, m.
    pub rim: f64,
}

/// Where each unknown sits: per ERE y, v, the column arms, the link arms;
/// the rim last.
#[derive(Debug, Clone, Copy)]
struct Layout {
    n: usize,
    na: usize,
}

impl Layout {
    fn block(&self) -> usize {
        3 + 2 * self.na
    }
    fn iy(&self, j: usize) -> usize {
        j * self.block()
    }
    fn iv(&self, j: usize) -> usize {
        self.iy(j) + 1
    }
    /// Partial sum of the column forces of EREs 0..=j: the rim's load
    /// equation as a chain, since one dense row would make the LU's
    /// column elimination tree (of A^T A) dense.
    fn is(&self, j: usize) -> usize {
        self.iy(j) + 2
    }
    fn if_(&self, j: usize, i: usize) -> usize {
        self.iy(j) + 3 + i
    }
    fn ig(&self, j: usize, i: usize) -> usize {
        self.iy(j) + 3 + self.na + i
    }
    fn ir(&self) -> usize {
        self.n * self.block()
    }
}

/// The assembled system's fixed pattern and symbolic LU, reused every step.
pub struct FullSystem {
    n: usize,
    na: usize,
    layout: Layout,
    symbolic: SymbolicSparseColMat<usize>,
    argsort: Argsort<usize>,
    lu: SymbolicLu<usize>,
    pattern: Vec<(usize, usize)>,
    values: Vec<f64>,
}

impl FullSystem {
    /// Number of unknowns.
    pub fn unknowns(&self) -> usize {
        self.layout.ir() + 1
    }

    /// Builds the pattern for `n` EREs with `na` arms and factorises it symbolically.
    pub fn new(n: usize, na: usize) -> Result<FullSystem, String> {
        let mut sys = FullSystem {
            n,
            na,
            layout: Layout { n, na },
            symbolic: SymbolicSparseColMat::try_new_from_indices(1, 1, &[Pair::new(0, 0)])
                .map_err(|e| format!("{e:?}"))?
                .0,
            argsort: SymbolicSparseColMat::try_new_from_indices(1, 1, &[Pair::new(0, 0)])
                .map_err(|e| format!("{e:?}"))?
                .1,
            lu: SymbolicLu::try_new(
                SymbolicSparseColMat::<usize>::try_new_from_indices(1, 1, &[Pair::new(0, 0)])
                    .map_err(|e| format!("{e:?}"))?
                    .0
                    .as_ref(),
            )
            .map_err(|e| format!("{e:?}"))?,
            pattern: Vec::new(),
            values: Vec::new(),
        };
        let mut p = Vec::new();
        let sys_l = sys.layout;
        let lay = &sys_l;
        for j in 0..n {
            let (y, v) = (lay.iy(j), lay.iv(j));
            let r = lay.ir();
            // Column arm rows: f - s c g (y - R).
            for i in 0..na {
                let row = lay.if_(j, i);
                p.extend([(row, row), (row, y), (row, r)]);
            }
            // Link arm rows: g - s c g (y_(j+1) - y_j); identity on the last ERE.
            for i in 0..na {
                let row = lay.ig(j, i);
                p.push((row, row));
                if j + 1 < n {
                    p.extend([(row, y), (row, lay.iy(j + 1))]);
                }
            }
            // Node row.
            p.extend([(y, y), (y, v), (y, r)]);
            if j + 1 < n {
                p.push((y, lay.iy(j + 1)));
            }
            if j > 0 {
                p.push((y, lay.iy(j - 1)));
            }
            for i in 0..na {
                p.push((y, lay.if_(j, i)));
                if j + 1 < n {
                    p.push((y, lay.ig(j, i)));
                }
                if j > 0 {
                    p.push((y, lay.ig(j - 1, i)));
                }
            }
            // Velocity row: v - gamma/(beta dt) y.
            p.extend([(v, v), (v, y)]);
            // Partial-sum row: S_j - S_(j-1) - f_col_j.
            let sj = lay.is(j);
            p.push((sj, sj));
            if j > 0 {
                p.push((sj, lay.is(j - 1)));
            }
            p.extend([(sj, y), (sj, r)]);
            for i in 0..na {
                p.push((sj, lay.if_(j, i)));
            }
        }
        // Rim row: S_(N-1) = F under load control, R fixed under position control.
        let r = lay.ir();
        p.extend([(r, r), (r, lay.is(n - 1))]);
        let size = sys.unknowns();
        let pairs: Vec<Pair<usize, usize>> = p.iter().map(|&(r, c)| Pair::new(r, c)).collect();
        let (symbolic, argsort) = SymbolicSparseColMat::try_new_from_indices(size, size, &pairs)
            .map_err(|e| format!("{e:?}"))?;
        sys.lu = SymbolicLu::try_new(symbolic.as_ref()).map_err(|e| format!("{e:?}"))?;
        sys.symbolic = symbolic;
        sys.argsort = argsort;
        sys.values = vec![0.0; p.len()];
        sys.pattern = p;
        Ok(sys)
    }

    /// One step from `chain`'s state that finds its own contact set: from
    /// the nodes the road reaches at their old heights, the system is solved
    /// and the set replaced by the nodes the road then penetrates, until it
    /// repeats (under load control with nothing in contact, the node nearest
    /// the road is put in contact, as the structured step does). Returns the
    /// solution, its contact set and the solves made.
    #[allow(clippy::too_many_arguments)]
    pub fn step_with_contact(
        &mut self,
        model: &ChainModel,
        table: &ArmTable,
        chain: &Chain,
        w_new: &[f64],
        drive: RimDrive,
        dt: f64,
        ga: &GenAlpha,
        max_iterations: usize,
    ) -> Result<(FullSolution, Vec<bool>, usize), String> {
        let n = self.n;
        let mut active: Vec<bool> = (0..n).map(|j| w_new[j] >= chain.y[j]).collect();
        let mut heights = chain.y.clone();
        for solves in 1..=max_iterations {
            if matches!(drive, RimDrive::Load(_)) && model.mass_kg == 0.0 && !active.contains(&true)
            {
                let nearest = (0..n)
                    .max_by(|&a, &b| (w_new[a] - heights[a]).total_cmp(&(w_new[b] - heights[b])))
                    .ok_or("no nodes")?;
                active[nearest] = true;
            }
            let sol = self.step(model, table, chain, &active, w_new, drive, dt, ga)?;
            let next: Vec<bool> = (0..n).map(|j| w_new[j] - sol.y[j] > 0.0).collect();
            if next == active {
                return Ok((sol, active, solves));
            }
            heights.copy_from_slice(&sol.y);
            active = next;
        }
        Err(format!(
            "the contact set did not settle in {max_iterations} solves"
        ))
    }

    /// One step from `chain`'s state with the contact set `active`, exactly
    /// the equations the structured step solves, assembled in full.
    #[allow(clippy::too_many_arguments)]
    pub fn step(
        &mut self,
        model: &ChainModel,
        table: &ArmTable,
        chain: &Chain,
        active: &[bool],
        w_new: &[f64],
        drive: RimDrive,
        dt: f64,
        ga: &GenAlpha,
    ) -> Result<FullSolution, String> {
        let (n, na) = (self.n, self.na);
        let lay = self.layout;
        let l0 = model.l0_m;
        let m = model.mass_kg;
        let mut rhs = vec![0.0; lay.ir() + 1];
        let mut k = 0usize;
        let vals = &mut self.values;
        let mut put = |v: f64| {
            vals[k] = v;
            k += 1;
        };
        let link_scale = |j: usize| 0.5 * (chain.scale[j] + chain.scale[j + 1]);
        let inv_gdt = if m > 0.0 {
            (1.0 - ga.am) * m / ((1.0 - ga.af) * ga.gamma * dt)
        } else {
            0.0
        };
        for j in 0..n {
            let s = chain.scale[j];
            let row_c = table.row(chain.bin_col[j]);
            for i in 0..na {
                let st = &row_c.arms[i];
                let cg = s * model.c_arm[i] * st.g;
                put(1.0);
                put(-cg);
                put(cg);
                rhs[lay.if_(j, i)] =
                    st.a * chain.column_arm_force(model, j, i) + cg * (l0 - chain.u[j]);
            }
            for i in 0..na {
                put(1.0);
                if j + 1 < n {
                    let st = &table.row(chain.bin_link[j]).arms[i];
                    let cg = link_scale(j) * model.ck_arm[i] * st.g;
                    put(cg);
                    put(-cg);
                    rhs[lay.ig(j, i)] =
                        st.a * chain.link_arm_force(model, j, i) - cg * chain.stretch(j);
                }
            }
            // Node row: column, links, contact, mass.
            let kr = if j + 1 < n {
                link_scale(j) * model.ck0
            } else {
                0.0
            };
            let kl = if j > 0 {
                link_scale(j - 1) * model.ck0
            } else {
                0.0
            };
            let contact = if active[j] { model.c_asp } else { 0.0 };
            put(s * model.c0 + kr + kl + contact);
            put(inv_gdt);
            put(-s * model.c0);
            if j + 1 < n {
                put(-kr);
            }
            if j > 0 {
                put(-kl);
            }
            for _ in 0..na {
                put(1.0);
                if j + 1 < n {
                    put(-1.0);
                }
                if j > 0 {
                    put(1.0);
                }
            }
            let mut b = -s * model.c0 * l0 + contact * w_new[j];
            if m > 0.0 {
                let (vn, an) = (chain.vel[j], chain.acc[j]);
                b -= ((1.0 - ga.am) * m * (-vn - dt * (1.0 - ga.gamma) * an) / (ga.gamma * dt)
                    + ga.am * m * an
                    + ga.af * chain.f_int[j])
                    / (1.0 - ga.af);
            }
            rhs[lay.iy(j)] = b;
            // Velocity row (Newmark): v' = v + dt((1-gamma) a + gamma a').
            if m > 0.0 {
                let c = ga.gamma / (ga.beta * dt);
                let (yn, vn, an) = (chain.y[j], chain.vel[j], chain.acc[j]);
                put(1.0);
                put(-c);
                rhs[lay.iv(j)] = vn + dt * (1.0 - ga.gamma) * an
                    - c * (yn + dt * vn)
                    - ga.gamma * dt * (1.0 / (2.0 * ga.beta) - 1.0) * an;
            } else {
                put(1.0);
                put(0.0);
            }
            // Partial sums of the column forces s c0 (y - R + L0) + sum f.
            put(1.0);
            if j > 0 {
                put(-1.0);
            }
            put(-s * model.c0);
            put(s * model.c0);
            for _ in 0..na {
                put(-1.0);
            }
            rhs[lay.is(j)] = s * model.c0 * l0;
        }
        let r = lay.ir();
        match drive {
            RimDrive::Load(force) => {
                put(0.0);
                put(1.0);
                rhs[r] = force;
            }
            RimDrive::Position(pos) => {
                put(1.0);
                put(0.0);
                rhs[r] = pos;
            }
        }
        debug_assert_eq!(k, self.pattern.len());
        let a = SparseColMat::new_from_argsort(self.symbolic.clone(), &self.argsort, &self.values)
            .map_err(|e| format!("{e:?}"))?;
        let lu =
            Lu::try_new_with_symbolic(self.lu.clone(), a.as_ref()).map_err(|e| format!("{e:?}"))?;
        let mut x = Mat::<f64>::from_fn(rhs.len(), 1, |i, _| rhs[i]);
        lu.solve_in_place(x.as_mut());
        let at = |i: usize| x[(i, 0)];
        Ok(FullSolution {
            y: (0..n).map(|j| at(lay.iy(j))).collect(),
            vel: (0..n).map(|j| at(lay.iv(j))).collect(),
            f_col: (0..n)
                .flat_map(|j| (0..na).map(move |i| (j, i)))
                .map(|(j, i)| at(lay.if_(j, i)))
                .collect(),
            f_link: (0..n.saturating_sub(1))
                .flat_map(|j| (0..na).map(move |i| (j, i)))
                .map(|(j, i)| at(lay.ig(j, i)))
                .collect(),
            rim: at(r),
        })
    }
}
