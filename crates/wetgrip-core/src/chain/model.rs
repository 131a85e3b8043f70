//! The constants of the ERE chain (MODEL.md 3), per unit width b = 1 m.

use super::arm::{ArmStep, FAST_A, SLOW_XI};
use super::ChainSettings;
use crate::material::Material;

/// Spring, damper and mass constants of one chain, SI (N/m, kg, s).
#[derive(Debug, Clone, PartialEq)]
pub struct ChainModel {
    /// Number of EREs.
    pub n: usize,
    /// ERE spacing, m.
    pub dx_m: f64,
    /// Unloaded column length (tread height) L0, m.
    pub l0_m: f64,
    /// Column equilibrium spring c0 = E0 dx b / L0, N/m.
    pub c0: f64,
    /// Column arm springs c_i = E_i dx b / L0, N/m.
    pub c_arm: Vec<f64>,
    /// 1 / c_i, m/N, for the arms' energies (every term has a modulus).
    pub inv_c_arm: Vec<f64>,
    /// Link equilibrium spring c_k0 = (E0 / L0) l_c^2 b / dx, N/m.
    pub ck0: f64,
    /// Link arm springs c_ki = (E_i / L0) l_c^2 b / dx, N/m: exactly
    /// `link_ratio` times the column's, so a link pass runs on the column's
    /// coefficients.
    pub ck_arm: Vec<f64>,
    /// c_ki / c_i = l_c^2 / dx^2, the same for every arm.
    pub link_ratio: f64,
    /// Relaxation times at the material's reference temperature, s.
    pub tau_ref_s: Vec<f64>,
    /// Contact spring c_asp = E_road dx b / L0, N/m.
    pub c_asp: f64,
    /// Node mass m = rho dx b L0 / 3, kg (0 when inertia is off).
    pub mass_kg: f64,
    /// The material (for the WLF shift and Kraus factors).
    pub material: Material,
}

impl ChainModel {
    /// Builds the constants from a material and the chain settings.
    pub fn new(material: &Material, s: &ChainSettings) -> ChainModel {
        let dx = s.spacing_m;
        let l0 = s.tread_height_m;
        let lc2 = s.coupling_length_m * s.coupling_length_m;
        // A zero-modulus term carries no force and no energy; dropping it
        // keeps 1 / c finite in the dissipation. Fastest arm first: the arms
        // a table treats as pure dampers are then a prefix.
        let mut terms: Vec<_> = material.terms().iter().filter(|t| t.e_pa > 0.0).collect();
        terms.sort_by(|a, b| a.tau_s.total_cmp(&b.tau_s));
        ChainModel {
            n: s.elements,
            dx_m: dx,
            l0_m: l0,
            c0: material.equilibrium_modulus() * dx / l0,
            c_arm: terms.iter().map(|t| t.e_pa * dx / l0).collect(),
            inv_c_arm: terms.iter().map(|t| 1.0 / (t.e_pa * dx / l0)).collect(),
            ck0: material.equilibrium_modulus() / l0 * lc2 / dx,
            ck_arm: terms
                .iter()
                .map(|t| t.e_pa * dx / l0 * (lc2 / (dx * dx)))
                .collect(),
            link_ratio: lc2 / (dx * dx),
            tau_ref_s: terms.iter().map(|t| t.tau_s).collect(),
            c_asp: s.road_modulus_pa * dx / l0,
            mass_kg: if s.inertia {
                s.mass_scale * material.density_kg_m3() * dx * l0 / 3.0
            } else {
                0.0
            },
            material: material.clone(),
        }
    }

    /// Whether neighbouring EREs are coupled (l_c > 0).
    pub fn has_links(&self) -> bool {
        self.ck0 > 0.0
    }

    /// Number of Prony arms per column (and per link).
    pub fn arms(&self) -> usize {
        self.c_arm.len()
    }

    /// The number of arms, fastest first, that are pure dampers at step
    /// `dt_s` (s) from temperature `t0_k` (K) up: exp(-dt/tau) <= [`FAST_A`].
    pub fn fast_arms(&self, t0_k: f64, dt_s: f64) -> usize {
        let shift = self.material.wlf_shift(t0_k);
        self.tau_ref_s
            .iter()
            .take_while(|&&tau| ArmStep::new(tau * shift, dt_s).a <= FAST_A)
            .count()
    }

    /// (sum c_i tau_i, sum c_i tau_i^2) of the first `fast` column arms, then
    /// of the link arms, at the reference temperature: N s/m and N s^2/m.
    pub fn fast_sums(&self, fast: usize) -> [f64; 4] {
        let sums = |c: &[f64]| {
            let k = c[..fast]
                .iter()
                .zip(&self.tau_ref_s)
                .map(|(c, t)| c * t)
                .sum::<f64>();
            let e = c[..fast]
                .iter()
                .zip(&self.tau_ref_s)
                .map(|(c, t)| c * t * t)
                .sum::<f64>();
            (k, e)
        };
        let (kc, ec) = sums(&self.c_arm);
        let (kl, el) = sums(&self.ck_arm);
        [kc, ec, kl, el]
    }

    /// The number of arms, slowest first, that [`SLOW_XI`] lets the chain
    /// lump for a reduced time of `xi_s` (s at the reference temperature):
    /// xi <= SLOW_XI tau_ref, at most `limit`.
    pub fn slow_arms(&self, xi_s: f64, limit: usize) -> usize {
        self.tau_ref_s
            .iter()
            .rev()
            .take_while(|&&tau| xi_s <= SLOW_XI * tau)
            .count()
            .min(limit)
    }

    /// [`ChainModel::slow_arms`] for a run of `duration_s` (s) at `t0_k` (K)
    /// that never heats: the lump a run starts with (heating only shortens
    /// the relaxation times, and the chain then gives arms back their state).
    pub fn slow_arms_for(&self, t0_k: f64, duration_s: f64, limit: usize) -> usize {
        self.slow_arms(duration_s / self.material.wlf_shift(t0_k), limit)
    }

    /// sum c_i tau_ref_i^-k, k = 0..3, over the last `slow` arms: the column
    /// springs' (N/m, N/(m s), N/(m s^2), N/(m s^3)), then the link springs'.
    pub fn slow_sums(&self, slow: usize) -> [[f64; 4]; 2] {
        let start = self.arms() - slow;
        let sums = |c: &[f64]| {
            let mut b = [0.0f64; 4];
            for (c, tau) in c[start..].iter().zip(&self.tau_ref_s[start..]) {
                let mut x = *c;
                for bk in &mut b {
                    *bk += x;
                    x /= tau;
                }
            }
            b
        };
        [sums(&self.c_arm), sums(&self.ck_arm)]
    }

    /// Highest node frequency with glassy stiffnesses, rad/s (MODEL.md 3):
    /// sqrt((c_asp + c0 + sum c_i + 4 (c_k0 + sum c_ki)) / m).
    pub fn max_frequency_rad_s(&self) -> f64 {
        if self.mass_kg <= 0.0 {
            return f64::INFINITY;
        }
        let k = self.c_asp
            + self.c0
            + self.c_arm.iter().sum::<f64>()
            + 4.0 * (self.ck0 + self.ck_arm.iter().sum::<f64>());
        (k / self.mass_kg).sqrt()
    }

    /// Kraus storage factor s'(eps) (1 without Kraus parameters or with strain off).
    pub fn storage_factor(&self, eps: f64, strain: bool) -> f64 {
        match (strain, self.material.kraus()) {
            (true, Some(k)) => k.storage_factor(eps),
            _ => 1.0,
        }
    }
}
