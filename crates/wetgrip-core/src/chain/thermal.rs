//! The flash-layer temperature of each ERE (MODEL.md 3, option `thermal`):
//! heated by its dissipation, relaxing toward T0, its arm coefficients
//! moved to its temperature bin.

use super::model::ChainModel;
use super::state::Chain;
use super::table::ArmTable;
use super::{ChainSettings, Conditions};

/// The per-ERE temperature model (MODEL.md 3, flash layer).
pub(super) struct Thermal {
    on: bool,
    t0_k: f64,
    /// rho c_p dx b d_h, J/K per ERE.
    heat_capacity: f64,
    /// tau_th, s.
    tau_s: f64,
    /// The rubber's highest temperature, K: a flash temperature above it
    /// ends the run (it also bounds the arm table's rows).
    t_max_k: f64,
}

/// A flash temperature that left the rubber's range, K.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct TooHot(pub(super) f64);

impl Thermal {
    pub(super) fn new(model: &ChainModel, s: &ChainSettings, c: &Conditions) -> Thermal {
        let m = &model.material;
        let rho_cp = m.density_kg_m3() * m.specific_heat_j_kg_k();
        let kappa = m.conductivity_w_m_k();
        let t_c = s.contact_length_m() / c.velocity_m_s;
        let d_h = s
            .thermal_layer_m
            .unwrap_or_else(|| (kappa * t_c / rho_cp).sqrt());
        Thermal {
            on: s.thermal,
            t0_k: c.temperature_k,
            heat_capacity: rho_cp * s.spacing_m * d_h,
            tau_s: d_h * d_h * rho_cp / kappa,
            t_max_k: m.temperature_range_k().1,
        }
    }

    /// Heats each ERE by its share of the step's dissipation, relaxes it
    /// toward T0, and moves columns and links whose temperature bin changed
    /// onto their new arm coefficients. An ERE hotter than the rubber's
    /// range (or not finite) stops the update with its temperature, before
    /// any table row is made for it.
    pub(super) fn apply(
        &self,
        chain: &mut Chain,
        model: &ChainModel,
        table: &mut ArmTable,
        dt: f64,
    ) -> Result<(), TooHot> {
        if !self.on {
            return Ok(());
        }
        let relax = (-dt / self.tau_s).exp();
        let inv_capacity = 1.0 / self.heat_capacity;
        let n = chain.n;
        let mut hot = 0;
        // One pass: link j - 1 takes its bin once both its ends are heated.
        for j in 0..n {
            let left = if j > 0 { chain.diss_link[j - 1] } else { 0.0 };
            let right = if j + 1 < n { chain.diss_link[j] } else { 0.0 };
            let heat = chain.diss_col[j] + 0.5 * (left + right);
            chain.temp[j] = self.t0_k + (chain.temp[j] - self.t0_k) * relax + heat * inv_capacity;
            if chain.temp[j] > self.t_max_k || chain.temp[j].is_nan() {
                return Err(TooHot(chain.temp[j]));
            }
            let bin = table.bin_of(chain.temp[j]);
            if bin != chain.bin_col[j] {
                table.ensure(bin, model);
                chain.bin_col[j] = bin;
                chain.refresh_column(model, table, j);
            }
            hot = hot.max(bin);
            if j > 0 {
                let bin = table.bin_of(0.5 * (chain.temp[j - 1] + chain.temp[j]));
                if bin != chain.bin_link[j - 1] {
                    table.ensure(bin, model);
                    chain.bin_link[j - 1] = bin;
                    chain.refresh_link(model, table, j - 1);
                }
                hot = hot.max(bin);
            }
        }
        chain.bin_hot = hot;
        Ok(())
    }
}
