//! Gas physics: humid-air and CO₂ densities, Gladstone–Dale constants against wavelength, n0
//! (docs/dataset.md section 2; eq. (A1) of the paper).

use crate::geometry::{Ambient, Gas, PlumeSpec};

/// Universal gas constant, J/(mol·K) (CODATA 2018, exact).
pub const R_UNIVERSAL_J_MOL_K: f64 = 8.314_462_618;
/// Molar mass of dry air, kg/mol (CIPM-2007 dry air with 400 ppm CO₂).
pub const M_DRY_AIR_KG_MOL: f64 = 0.028_965_46;
/// Molar mass of water, kg/mol.
pub const M_WATER_KG_MOL: f64 = 0.018_015_28;
/// Molar mass of CO₂, kg/mol.
pub const M_CO2_KG_MOL: f64 = 0.044_009_5;
/// 0 °C in kelvin.
pub const ZERO_C_K: f64 = 273.15;

/// Saturation vapour pressure of water over liquid water, Pa, by the Buck (1996) equation
/// `e_s = 611.21·exp((18.678 − T/234.5)·(T/(257.14 + T)))`, T in °C (A. L. Buck, "New
/// equations for computing vapor pressure and enhancement factor", J. Appl. Meteor. 20 (1981)
/// 1527–1532, constants as updated in the Buck Research CR-1A manual, 1996). Within 0.05 %
/// of the IAPWS-95 values from −40 to 50 °C.
pub fn saturation_vapour_pressure_pa(temperature_c: f64) -> f64 {
    let t = temperature_c;
    611.21 * ((18.678 - t / 234.5) * (t / (257.14 + t))).exp()
}

/// Density of humid air, kg/m³, as an ideal mixture of dry air and water vapour:
/// `ρ = (p − e)·M_d/(R·T) + e·M_w/(R·T)`, `e = RH·e_s(T)`.
pub fn humid_air_density_kg_m3(temperature_c: f64, pressure_pa: f64, relative_humidity: f64) -> f64 {
    let t_k = temperature_c + ZERO_C_K;
    let e = relative_humidity * saturation_vapour_pressure_pa(temperature_c);
    ((pressure_pa - e) * M_DRY_AIR_KG_MOL + e * M_WATER_KG_MOL) / (R_UNIVERSAL_J_MOL_K * t_k)
}

/// Density of pure CO₂ as an ideal gas, kg/m³.
pub fn co2_density_kg_m3(temperature_c: f64, pressure_pa: f64) -> f64 {
    pressure_pa * M_CO2_KG_MOL / (R_UNIVERSAL_J_MOL_K * (temperature_c + ZERO_C_K))
}

/// Density of a CO₂ volume fraction `x` mixed into the ambient air, kg/m³:
/// `ρ = x·ρ_CO₂(T, p) + (1 − x)·ρ_humid air(T, p, RH)` (section 2; reproduces Table 1).
pub fn mixture_density_kg_m3(ambient: &Ambient, co2_fraction: f64) -> f64 {
    let air = ambient_density_kg_m3(ambient);
    let co2 = co2_density_kg_m3(ambient.temperature_c, ambient.pressure_pa);
    co2_fraction * co2 + (1.0 - co2_fraction) * air
}

/// Ambient density ρ0, kg/m³.
pub fn ambient_density_kg_m3(ambient: &Ambient) -> f64 {
    humid_air_density_kg_m3(ambient.temperature_c, ambient.pressure_pa, ambient.relative_humidity)
}

/// Density of dry standard air (15 °C, 101 325 Pa), kg/m³: the reference of [`gladstone_dale_air`].
pub fn standard_air_density_kg_m3() -> f64 {
    101_325.0 * M_DRY_AIR_KG_MOL / (R_UNIVERSAL_J_MOL_K * (15.0 + ZERO_C_K))
}

/// Gladstone–Dale constant of dry air, m³/kg, at vacuum wavelength `wavelength_nm`: the
/// refractivity of standard air by Ciddor's dispersion formula (P. E. Ciddor, "Refractive index
/// of air: new equations for the visible and near infrared", Appl. Opt. 35 (1996) 1566–1573,
/// eq. (1): `10⁸(n − 1) = 5792105/(238.0185 − σ²) + 167917/(57.362 − σ²)`, σ in µm⁻¹) divided
/// by the density of standard air. About 2.268e-4 at 550 nm.
pub fn gladstone_dale_air(wavelength_nm: f64) -> f64 {
    let sigma2 = (1000.0 / wavelength_nm).powi(2);
    let refractivity = (5_792_105.0 / (238.0185 - sigma2) + 167_917.0 / (57.362 - sigma2)) * 1e-8;
    refractivity / standard_air_density_kg_m3()
}

/// Gladstone–Dale constant of CO₂, m³/kg, at `wavelength_nm`: the dispersion formula of
/// Bideau-Mehu, Guern, Abjean and Johannin-Gilles (Opt. Commun. 9 (1973) 432–434), for 0 °C and
/// 101 325 Pa, divided by the real-gas density of CO₂ there, 1.9770 kg/m³. About 2.277e-4 at
/// 550 nm.
pub fn gladstone_dale_co2(wavelength_nm: f64) -> f64 {
    let s2 = (1000.0 / wavelength_nm).powi(2);
    let refractivity = 6.991_00e-2 / (166.175 - s2)
        + 1.447_20e-3 / (79.609 - s2)
        + 6.429_41e-5 / (56.306_4 - s2)
        + 5.213_06e-5 / (46.019_6 - s2)
        + 1.468_47e-6 / (0.058_473_8 - s2);
    refractivity / 1.9770
}

/// Effective Gladstone–Dale constant of pure CO₂ displacing the ambient air,
/// `G = (G_CO₂·ρ_CO₂ − G_air·ρ0)/(ρ_CO₂ − ρ0)` (section 2). About 2.29e-4 at 550 nm and room
/// conditions. It is the same for any CO₂ fraction since both `n` and `ρ` mix linearly.
pub fn effective_gladstone_dale_co2(ambient: &Ambient, wavelength_nm: f64) -> f64 {
    let rho0 = ambient_density_kg_m3(ambient);
    let rho_co2 = co2_density_kg_m3(ambient.temperature_c, ambient.pressure_pa);
    (gladstone_dale_co2(wavelength_nm) * rho_co2 - gladstone_dale_air(wavelength_nm) * rho0)
        / (rho_co2 - rho0)
}

/// Ambient refractive index `n0 = 1 + G_air(λ)·ρ0` (water vapour's ~1e-6 neglected, section 2).
pub fn ambient_refractive_index(ambient: &Ambient, wavelength_nm: f64) -> f64 {
    1.0 + gladstone_dale_air(wavelength_nm) * ambient_density_kg_m3(ambient)
}

/// The plume's effective G from `[plume]`: the explicit constant, or that of its gas.
pub fn plume_gladstone_dale(plume: &PlumeSpec, ambient: &Ambient, wavelength_nm: f64) -> f64 {
    plume.gladstone_dale_m3_per_kg.unwrap_or(match plume.gas {
        Gas::Air => gladstone_dale_air(wavelength_nm),
        Gas::Co2 => effective_gladstone_dale_co2(ambient, wavelength_nm),
    })
}

/// Density of air heated to `temperature_c` at the ambient pressure and water content, kg/m³
/// (used for hot-air plumes; the vapour partial pressure is that of the ambient).
pub fn hot_air_density_kg_m3(ambient: &Ambient, temperature_c: f64) -> f64 {
    let e = ambient.relative_humidity * saturation_vapour_pressure_pa(ambient.temperature_c);
    let t_k = temperature_c + ZERO_C_K;
    ((ambient.pressure_pa - e) * M_DRY_AIR_KG_MOL + e * M_WATER_KG_MOL) / (R_UNIVERSAL_J_MOL_K * t_k)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper_lab() -> Ambient {
        Ambient { temperature_c: 22.0, pressure_pa: 96_800.0, relative_humidity: 0.56 }
    }

    #[test]
    fn table1_mixture_densities_within_0p1_percent() {
        // Paper, Table 1: theoretical densities at 22 °C, 0.968 bar.
        for (x, want) in [(0.5, 1.436), (0.7, 1.556), (1.0, 1.736)] {
            let got = mixture_density_kg_m3(&paper_lab(), x);
            assert!(((got - want) / want).abs() < 1e-3, "X={x}: {got} vs {want}");
        }
    }

    #[test]
    fn buck_matches_iapws_reference_points() {
        // IAPWS-95 saturation pressures: 20 °C 2339.2 Pa, 0.01 °C 611.66 Pa, 40 °C 7384.9 Pa.
        for (t, want) in [(20.0, 2339.2), (0.01, 611.66), (40.0, 7384.9)] {
            let got = saturation_vapour_pressure_pa(t);
            assert!(((got - want) / want).abs() < 1e-3, "{t} °C: {got}");
        }
    }

    #[test]
    fn independent_example_ambient_and_constants() {
        // truth.json of shared/examples/lab-pipe-independent.
        let a = paper_lab();
        assert!((ambient_density_kg_m3(&a) - 1.1359226030811518).abs() < 2e-4);
        assert!((ambient_refractive_index(&a, 550.0) - 1.0002576362405016).abs() < 1e-7);
        assert!((gladstone_dale_air(550.0) / 2.2680791790110263e-4 - 1.0).abs() < 1e-3);
        // Spec: G_air ≈ 2.26e-4, G_CO2 ≈ 2.27e-4, effective ≈ 2.29e-4 at 550 nm.
        assert!((gladstone_dale_co2(550.0) - 2.27e-4).abs() < 0.01e-4);
        assert!((effective_gladstone_dale_co2(&a, 550.0) - 2.29e-4).abs() < 0.01e-4);
    }

    #[test]
    fn dispersion_is_normal() {
        // Refractivity falls with wavelength in the visible.
        assert!(gladstone_dale_air(450.0) > gladstone_dale_air(650.0));
        assert!(gladstone_dale_co2(450.0) > gladstone_dale_co2(650.0));
        // Edlén/Ciddor: (n−1)·1e8 of standard air at 633 nm is 27653 ± 5.
        let n1 = gladstone_dale_air(632.99) * standard_air_density_kg_m3();
        assert!((n1 * 1e8 - 27653.0).abs() < 10.0, "{}", n1 * 1e8);
    }
}
