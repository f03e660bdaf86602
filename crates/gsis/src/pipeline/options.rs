//! Choices of `gsis run`: from command-line flags over the `[processing]` table of rig.toml over
//! the defaults.

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Every choice of the pipeline; each field's default works on the built-in scenes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RunOptions {
    /// Displacement method: `farneback` or `dic` (default: the flow module's default).
    pub flow_method: Option<String>,
    /// Reconstruction method by name; default: Abel for one or two cameras, the default
    /// few-view method for more.
    pub tomo_method: Option<String>,
    /// Mask level as a fraction of each slice's peak (spec section 6; default 0.5).
    pub threshold: f64,
    /// Integer binning of the displacement before the Poisson solve (default 1: none).
    pub binning: usize,
    /// Write the PNG pictures, the iso-surface (`.vtp`, `.stl`) and index.html (default true).
    pub pictures: bool,
    /// Where `w_ray` is refined at pixel scale: `full` (every pixel, the default), `band` (the
    /// columns the reconstruction reads, plus a margin; see `pipeline::band`: faster where the
    /// Z range is short, but on lab-pipe its beam columns came out up to 2 % below `full`'s, the
    /// seam with the windowed field reaching into the band through the Poisson solve) or
    /// `none` (the windowed estimate carried to the ray grid).
    pub refine: String,
    /// 95 % intervals on every figure (docs/dataset.md section 8, from reconstructions without each
    /// camera in turn; `--intervals`). Off by default: a jackknife over cameras takes a view
    /// that the field corrections masked in part for a disagreement between the views, so it
    /// widens the interval of a well-measured beam past 10 % (a false `low_confidence`); and
    /// it costs one more reconstruction per camera and frame.
    pub intervals: bool,
    /// Files of the report's line plots: `svg` (the default), `png` or `both`.
    pub figure_format: crate::volume::FigureFormat,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            flow_method: None,
            tomo_method: None,
            threshold: 0.5,
            binning: 1,
            pictures: true,
            refine: "full".into(),
            intervals: false,
            figure_format: crate::volume::FigureFormat::Svg,
        }
    }
}

impl RunOptions {
    /// Reads `[processing]` of rig.toml (keys as the fields above); unknown keys are errors
    /// naming them, since a mistyped stage choice would silently change the result.
    pub fn from_processing(table: Option<&toml::Table>, rig_path: &std::path::Path) -> Result<Self> {
        let Some(t) = table else { return Ok(RunOptions::default()) };
        let known = [
            "flow_method",
            "tomo_method",
            "threshold",
            "binning",
            "pictures",
            "refine",
            "intervals",
            "figure_format",
        ];
        if let Some(k) = t.keys().find(|k| !known.contains(&k.as_str())) {
            return Err(Error::config(
                rig_path,
                format!("processing.{k}"),
                format!("unknown key; known keys are {}", known.join(", ")),
            ));
        }
        let opts: RunOptions = toml::Value::Table(t.clone())
            .try_into()
            .map_err(|e: toml::de::Error| Error::config(rig_path, "processing", e.to_string().trim()))?;
        opts.validate().map_err(|(k, why)| Error::config(rig_path, format!("processing.{k}"), why))?;
        Ok(opts)
    }

    /// Checks ranges; the error is `(key, reason)`.
    pub fn validate(&self) -> std::result::Result<(), (String, String)> {
        if !(self.threshold > 0.0 && self.threshold < 1.0) {
            return Err((
                "threshold".into(),
                format!("{} must lie strictly between 0 and 1", self.threshold),
            ));
        }
        if !["band", "full", "none"].contains(&self.refine.as_str()) {
            return Err(("refine".into(), format!("`{}` is not one of band, full, none", self.refine)));
        }
        if self.binning == 0 || self.binning > 16 {
            return Err(("binning".into(), format!("{} must be 1..16", self.binning)));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    #[test]
    fn processing_table_overrides_defaults_and_rejects_typos() {
        let t: toml::Table = toml::from_str("threshold = 0.3\nflow_method = \"dic\"").unwrap();
        let o = RunOptions::from_processing(Some(&t), Path::new("rig.toml")).unwrap();
        assert_eq!(o.threshold, 0.3);
        assert_eq!(o.flow_method.as_deref(), Some("dic"));
        assert!(o.pictures);
        let t: toml::Table = toml::from_str("treshold = 0.3").unwrap();
        let e = RunOptions::from_processing(Some(&t), Path::new("rig.toml")).unwrap_err().to_string();
        assert!(e.contains("processing.treshold"), "{e}");
        let t: toml::Table = toml::from_str("threshold = 1.5").unwrap();
        assert!(RunOptions::from_processing(Some(&t), Path::new("rig.toml")).is_err());
    }
}
