//! `gsis gas`: the gas physics of docs/dataset.md section 2 as JSON.

use gsis::geometry::Ambient;
use gsis::physics;

/// Arguments of `gsis gas`.
#[derive(clap::Args)]
pub struct Args {
    /// Ambient temperature, °C.
    #[arg(long, allow_negative_numbers = true)]
    temperature_c: f64,
    /// Ambient absolute pressure, Pa (0.968 bar = 96800 Pa).
    #[arg(long)]
    pressure_pa: f64,
    /// Relative humidity as a fraction 0..1.
    #[arg(long)]
    rh: f64,
    /// CO₂ volume fraction mixed into the ambient air, 0..1.
    #[arg(long, default_value_t = 0.0)]
    co2: f64,
    /// Vacuum wavelength, nm.
    #[arg(long, default_value_t = 550.0)]
    wavelength_nm: f64,
}

/// Prints the JSON object of the spec.
pub fn run(a: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        (-100.0..1500.0).contains(&a.temperature_c),
        "--temperature-c {} is out of range",
        a.temperature_c
    );
    anyhow::ensure!(
        a.pressure_pa > 1000.0 && a.pressure_pa < 1e7,
        "--pressure-pa {} is out of range (Pa)",
        a.pressure_pa
    );
    anyhow::ensure!((0.0..=1.0).contains(&a.rh), "--rh {} must be a fraction in 0..1", a.rh);
    anyhow::ensure!((0.0..=1.0).contains(&a.co2), "--co2 {} must be a fraction in 0..1", a.co2);
    anyhow::ensure!(
        a.wavelength_nm > 200.0 && a.wavelength_nm < 2000.0,
        "--wavelength-nm {} is out of range",
        a.wavelength_nm
    );
    let ambient =
        Ambient { temperature_c: a.temperature_c, pressure_pa: a.pressure_pa, relative_humidity: a.rh };
    let out = serde_json::json!({
        "ambient_density_kg_m3": physics::ambient_density_kg_m3(&ambient),
        "co2_density_kg_m3": physics::co2_density_kg_m3(a.temperature_c, a.pressure_pa),
        "mixture_density_kg_m3": physics::mixture_density_kg_m3(&ambient, a.co2),
        "refractive_index": physics::ambient_refractive_index(&ambient, a.wavelength_nm),
        "gladstone_dale_air_m3_per_kg": physics::gladstone_dale_air(a.wavelength_nm),
        "plume_gladstone_dale_m3_per_kg": physics::effective_gladstone_dale_co2(&ambient, a.wavelength_nm),
        "co2_fraction": a.co2,
        "wavelength_nm": a.wavelength_nm,
    });
    println!("{}", serde_json::to_string_pretty(&out)?);
    Ok(())
}
