//! End-to-end tests of the `gsis` binary.

use std::process::Command;

fn gsis() -> Command {
    Command::new(env!("CARGO_BIN_EXE_gsis"))
}

#[test]
fn gas_reproduces_paper_table1() {
    // Paper, Table 1 (22 °C, 0.968 bar, RH 0.56): 1.436, 1.556, 1.736 kg/m³ within 0.1 %.
    for (x, want) in [("0.5", 1.436), ("0.7", 1.556), ("1.0", 1.736)] {
        let out = gsis()
            .args(["gas", "--temperature-c", "22", "--pressure-pa", "96800", "--rh", "0.56", "--co2", x])
            .output()
            .unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
        let got = v["mixture_density_kg_m3"].as_f64().unwrap();
        assert!(((got - want) / want).abs() < 1e-3, "X={x}: {got}");
        for key in [
            "ambient_density_kg_m3",
            "co2_density_kg_m3",
            "refractive_index",
            "gladstone_dale_air_m3_per_kg",
            "plume_gladstone_dale_m3_per_kg",
        ] {
            assert!(v[key].is_number(), "{key} missing");
        }
    }
}

#[test]
fn gas_rejects_percent_humidity() {
    let out = gsis()
        .args(["gas", "--temperature-c", "22", "--pressure-pa", "96800", "--rh", "56"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("--rh"));
}
