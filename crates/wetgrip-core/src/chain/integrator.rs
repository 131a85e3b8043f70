//! Generalized-alpha time integration of the node masses (MODEL.md 3,
//! option `inertia`; Chung & Hulbert 1993, rho_inf = 0.8 by default).

// The node arrays are index-parallel.
#![allow(clippy::needless_range_loop)]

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

    /// The mass term's stiffness m (1 - am) / ((1 - af) beta dt^2), N/m, of
    /// a node of mass `m` (kg) over a step `dt` (s).
    pub(super) fn mass_diagonal(&self, m: f64, dt: f64) -> f64 {
        m * (1.0 - self.am) / ((1.0 - self.af) * self.beta * dt * dt)
    }

    /// The known part of the mass term's right side per node, N: from the
    /// heights `y` (m), velocities, accelerations and net internal forces
    /// `f_int` (N) at the step's start.
    pub(super) fn mass_rhs(
        &self,
        m: f64,
        dt: f64,
        (y, vel, acc, f_int): (&[f64], &[f64], &[f64], &[f64]),
        out: &mut [f64],
    ) {
        let c1 = 1.0 / (self.beta * dt * dt);
        let c2 = 1.0 / (2.0 * self.beta) - 1.0;
        for j in 0..out.len() {
            let pred = m * (1.0 - self.am) * ((y[j] + dt * vel[j]) * c1 + c2 * acc[j]);
            out[j] = (pred - self.am * m * acc[j] - self.af * f_int[j]) / (1.0 - self.af);
        }
    }

    /// The Newmark relations: velocities (m/s) and accelerations (m/s^2) of
    /// nodes that moved from `y` to `y_new` (m) in `dt` (s).
    pub(super) fn advance(
        &self,
        dt: f64,
        y: &[f64],
        y_new: &[f64],
        vel: &mut [f64],
        acc: &mut [f64],
    ) {
        let c1 = 1.0 / (self.beta * dt * dt);
        let c2 = 1.0 / (2.0 * self.beta) - 1.0;
        for j in 0..vel.len() {
            let a_new = (y_new[j] - y[j] - dt * vel[j]) * c1 - c2 * acc[j];
            vel[j] += dt * ((1.0 - self.gamma) * acc[j] + self.gamma * a_new);
            acc[j] = a_new;
        }
    }
}
