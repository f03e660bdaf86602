//! A small scene both `simulate` tests run: two cameras of 160×120 px at 45° and 135°, aligned
//! images, no sensor noise (frames compare exactly), a grid of 5 slices (Z = −10 … 10 mm) and a
//! 22 mm top-hat CO₂ jet.

/// The scene file's text.
pub const SMALL: &str = r#"
[scene]
name = "small-two-cameras"
width_px = 160
height_px = 120
misalignment = "none"

[ambient]
temperature_c = 22.0
pressure_pa = 96800.0
relative_humidity = 0.56

[plume]
gas = "co2"

[reconstruction]
diameter_mm = 60.0
voxel_mm = 1.0
z_range_mm = [-10.0, 10.0]
dz_mm = 5.0

[[camera]]
name = "left"
angle_deg = 45.0
focal_length_mm = 16.0
pixel_pitch_um = 39.28
distance_to_axis_mm = 1000.0
axis_to_background_mm = 800.0

[[camera]]
name = "right"
angle_deg = 135.0
focal_length_mm = 16.0
pixel_pitch_um = 39.28
distance_to_axis_mm = 1000.0
axis_to_background_mm = 800.0

[[phantom]]
kind = "jet"
profile = "tophat"
co2_fraction = 1.0
radius_mm = 11.0
edge_mm = 1.0
"#;
