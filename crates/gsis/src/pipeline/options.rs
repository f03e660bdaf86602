//! Choices of `gsis run`, typed per stage: from command-line flags over the `[processing]`
//! table of rig.toml (docs/dataset.md section 4) over the defaults. Every value is checked when
//! the table is read, before any image is: an error names the file, the key and the problem.

use std::path::Path;
use std::str::FromStr;

use serde::de::DeserializeOwned;

use crate::error::{Error, Result};
use crate::{field, flow, tomo};

/// Where `w_ray` is refined at pixel scale (flow::refine).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Refine {
    /// Every pixel (the default).
    #[default]
    Full,
    /// The columns the reconstruction reads, plus a margin (see `pipeline::band`): faster
    /// where the Z range is short, but on lab-pipe its beam columns came out up to 2 % below
    /// `full`'s, the seam with the windowed field reaching into the band through the Poisson
    /// solve.
    Band,
    /// Nowhere: the windowed estimate carried to the ray grid.
    None,
}

impl std::fmt::Display for Refine {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Refine::Full => "full",
            Refine::Band => "band",
            Refine::None => "none",
        })
    }
}

impl FromStr for Refine {
    type Err = Error;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "full" => Ok(Refine::Full),
            "band" => Ok(Refine::Band),
            "none" => Ok(Refine::None),
            other => Err(Error::param("refine", format!("`{other}` is not one of band, full, none"))),
        }
    }
}

/// Every choice of the pipeline; each field's default works on the built-in scenes.
#[derive(Debug, Clone, PartialEq)]
pub struct RunOptions {
    /// Displacement estimator with its parameters (Sect. 2.3; `flow_method`, and
    /// `[processing.farneback]` or `[processing.dic]`).
    pub flow: flow::Method,
    /// Where `w_ray` is refined at pixel scale (`refine`).
    pub refine: Refine,
    /// The refinement's parameters (`[processing.refinement]`).
    pub refinement: flow::RefineParams,
    /// Whether the field corrections run (`[processing.field] enabled`, default true). Off,
    /// each frame is used as read: no brightness or blur matching, no mask, no motion removed,
    /// no camera refused; gain, blur and residual are `null` in summary.json (docs/dataset.md
    /// section 4.1).
    pub field_corrections: bool,
    /// The field corrections' parameters (docs/dataset.md section 8; `[processing.field]`).
    pub field: field::FieldParams,
    /// Integer binning of the displacement before the Poisson solve (Sect. 2.4; `binning`,
    /// default 1: none).
    pub binning: usize,
    /// Reconstruction method (Sect. 2.6; `tomo_method`); `None`: Abel for one or two cameras,
    /// TV for more.
    pub tomo: Option<tomo::Method>,
    /// Every reconstruction method's parameters (`[processing.tv]`, `[processing.sart]`,
    /// `[processing.paper]`, `[processing.abel]`).
    pub tomo_params: tomo::Params,
    /// Mask level as a fraction of each slice's peak (Sect. 3.3, docs/dataset.md section 6;
    /// `threshold`, default 0.5).
    pub threshold: f64,
    /// 95 % intervals on every figure (docs/dataset.md section 8, from reconstructions without
    /// each camera in turn; `intervals`, `--intervals`). Off by default: a jackknife over
    /// cameras takes a view that the field corrections masked in part for a disagreement
    /// between the views, so it widens the interval of a well-measured beam past 10 % (a false
    /// `low_confidence`); and it costs one more reconstruction per camera and frame.
    pub intervals: bool,
    /// Write the PNG pictures, the iso-surface (`.vtp`, `.stl`) and index.html (`pictures`,
    /// default true).
    pub pictures: bool,
    /// Files of the report's line plots: `svg` (the default), `png` or `both`
    /// (`figure_format`, `--figure-format`).
    pub figure_format: crate::volume::FigureFormat,
}

impl Default for RunOptions {
    fn default() -> Self {
        RunOptions {
            flow: flow::Method::default(),
            refine: Refine::Full,
            refinement: flow::RefineParams::default(),
            field_corrections: true,
            field: field::FieldParams::default(),
            binning: 1,
            tomo: None,
            tomo_params: tomo::Params::default(),
            threshold: 0.5,
            intervals: false,
            pictures: true,
            figure_format: crate::volume::FigureFormat::Svg,
        }
    }
}

/// The keys of `[processing]` that hold a value, and the tables that hold a stage's parameters.
const KEYS: &[&str] = &[
    "flow_method",
    "tomo_method",
    "threshold",
    "binning",
    "pictures",
    "refine",
    "intervals",
    "figure_format",
];
const TABLES: &[&str] = &["farneback", "dic", "refinement", "field", "tv", "sart", "paper", "fbp", "abel"];

/// The names of the enumerated parameters, as rig.toml and summary.json write them.
pub const FILL_MODES: &[(&str, tomo::wedge::FillMode)] =
    &[("linear", tomo::wedge::FillMode::Linear), ("stretch", tomo::wedge::FillMode::Stretch)];
/// See [`FILL_MODES`].
pub const SART_ORDERS: &[(&str, tomo::sart::Order)] =
    &[("spread", tomo::sart::Order::Spread), ("sequential", tomo::sart::Order::Sequential)];
/// See [`FILL_MODES`].
pub const FBP_FILTERS: &[(&str, tomo::fbp::Filter)] =
    &[("shepp-logan", tomo::fbp::Filter::SheppLogan), ("ram-lak", tomo::fbp::Filter::RamLak)];
/// See [`FILL_MODES`].
pub const PRIORS: &[(&str, flow::refine::PriorShape)] =
    &[("cauchy", flow::refine::PriorShape::Cauchy), ("charbonnier", flow::refine::PriorShape::Charbonnier)];

/// The name of `value` in one of the tables above.
pub(crate) fn name_of<T: PartialEq>(names: &[(&'static str, T)], value: &T) -> &'static str {
    names.iter().find(|(_, v)| v == value).map_or("?", |(n, _)| n)
}

/// One table of rig.toml being read: its dotted name, for the errors.
struct Table<'a> {
    table: &'a toml::Table,
    name: String,
    path: &'a Path,
}

impl Table<'_> {
    fn error(&self, key: &str, why: impl Into<String>) -> Error {
        Error::config(self.path, format!("{}.{key}", self.name), why)
    }

    /// Refuses every key not in `known`, since a mistyped choice would silently change the result.
    fn only(&self, known: &[&str]) -> Result<()> {
        match self.table.keys().find(|k| !known.contains(&k.as_str())) {
            Some(k) => Err(self.error(k, format!("unknown key; known keys are {}", known.join(", ")))),
            None => Ok(()),
        }
    }

    fn get<T: DeserializeOwned>(&self, key: &str) -> Result<Option<T>> {
        let Some(v) = self.table.get(key) else { return Ok(None) };
        v.clone()
            .try_into()
            .map(Some)
            .map_err(|e: toml::de::Error| self.error(key, format!("{}: {v}", e.message().trim())))
    }

    /// Sets `*field` from `key` where the table has it.
    fn set<T: DeserializeOwned>(&self, key: &str, field: &mut T) -> Result<()> {
        if let Some(v) = self.get(key)? {
            *field = v;
        }
        Ok(())
    }

    /// Sets `*field` from `key`, a name of `names`.
    fn choice<T: Copy>(&self, key: &str, names: &[(&str, T)], field: &mut T) -> Result<()> {
        let Some(name) = self.get::<String>(key)? else { return Ok(()) };
        match names.iter().find(|(n, _)| *n == name) {
            Some((_, v)) => {
                *field = *v;
                Ok(())
            }
            None => {
                let known: Vec<&str> = names.iter().map(|(n, _)| *n).collect();
                Err(self.error(key, format!("`{name}` is not one of {}", known.join(", "))))
            }
        }
    }

    fn sub(&self, key: &str) -> Result<Option<Table<'_>>> {
        match self.table.get(key) {
            None => Ok(None),
            Some(toml::Value::Table(t)) => {
                Ok(Some(Table { table: t, name: format!("{}.{key}", self.name), path: self.path }))
            }
            Some(v) => Err(self.error(key, format!("must be a table of parameters, found {}", v.type_str()))),
        }
    }

    /// A parameter error of the stage reported at this table's key.
    fn param(&self, e: Error) -> Error {
        match e.into_param() {
            Ok((name, reason)) => self.error(&name, reason),
            Err(other) => other,
        }
    }
}

/// Sets each named field of `$target` from the table's key of the same name.
/// `choose [field: NAMES, ...]` reads those fields as names of their tables; `also [key, ...]`
/// are keys the caller reads itself.
macro_rules! fields {
    ($t:expr, $target:expr, [$($field:ident),* $(,)?]
     $(, choose [$($cfield:ident : $names:expr),* $(,)?])?
     $(, also [$($other:literal),* $(,)?])?) => {{
        let t = &$t;
        t.only(&[$(stringify!($field),)* $($(stringify!($cfield),)*)? $($($other,)*)?])?;
        $( t.set(stringify!($field), &mut $target.$field)?; )*
        $($( t.choice(stringify!($cfield), $names, &mut $target.$cfield)?; )*)?
    }};
}

impl RunOptions {
    /// Reads `[processing]` of rig.toml (keys as documented in docs/dataset.md section 4) and
    /// checks every value; unknown keys are errors naming them.
    pub fn from_processing(table: Option<&toml::Table>, rig_path: &Path) -> Result<Self> {
        let mut o = RunOptions::default();
        let Some(table) = table else { return Ok(o) };
        let t = Table { table, name: "processing".into(), path: rig_path };
        let known: Vec<&str> = KEYS.iter().chain(TABLES).copied().collect();
        t.only(&known)?;
        if let Some(m) = t.get::<String>("flow_method")? {
            o.set_flow_method(&m).map_err(|e| t.param(rename(e, "flow_method")))?;
        }
        if let Some(m) = t.get::<String>("tomo_method")? {
            o.set_tomo_method(&m).map_err(|e| t.param(rename(e, "tomo_method")))?;
        }
        if let Some(r) = t.get::<String>("refine")? {
            o.refine = r.parse().map_err(|e| t.param(e))?;
        }
        t.set("threshold", &mut o.threshold)?;
        t.set("binning", &mut o.binning)?;
        t.set("pictures", &mut o.pictures)?;
        t.set("intervals", &mut o.intervals)?;
        if let Some(f) = t.get::<String>("figure_format")? {
            o.figure_format = match f.as_str() {
                "svg" => crate::volume::FigureFormat::Svg,
                "png" => crate::volume::FigureFormat::Png,
                "both" => crate::volume::FigureFormat::Both,
                other => {
                    return Err(t.error("figure_format", format!("`{other}` is not one of svg, png, both")))
                }
            };
        }
        for (name, other) in [("farneback", "dic"), ("dic", "farneback")] {
            if let Some(sub) = t.sub(name)? {
                if o.flow.name() != name {
                    return Err(t.error(name, format!("parameters of {name}, but flow_method is {other}")));
                }
                match &mut o.flow {
                    flow::Method::Farneback(p) => *p = sub_params(&sub)?,
                    flow::Method::Dic(p) => *p = sub_params(&sub)?,
                }
            }
        }
        if let Some(sub) = t.sub("refinement")? {
            let p = &mut o.refinement;
            fields!(
                sub,
                p,
                [
                    steps,
                    cg_iterations,
                    cg_tolerance,
                    smoothness,
                    edge_scale,
                    spline_degree,
                    presmooth_px,
                    zero_weight,
                    zero_scale_px
                ],
                choose [prior: PRIORS]
            );
        }
        if let Some(sub) = t.sub("field")? {
            let p = &mut o.field;
            fields!(
                sub,
                p,
                [
                    block_px,
                    border_px,
                    min_ncc,
                    min_contrast,
                    dilate_px,
                    min_motion_px,
                    min_gain_change,
                    max_motion_px,
                    max_roll_deg,
                    max_masked_fraction,
                    max_masked_in_plume,
                    blur_tolerance,
                    min_blur_px,
                    init_margin_px,
                ],
                also["enabled"]
            );
            sub.set("enabled", &mut o.field_corrections)?;
        }
        if let Some(sub) = t.sub("tv")? {
            let p = &mut o.tomo_params.tv;
            fields!(
                sub,
                p,
                [
                    iterations,
                    tolerance,
                    lambda_rel,
                    lambda_auto,
                    discrepancy_tau,
                    hull_rel,
                    hull_margin_px,
                    sign,
                    tv_scale,
                    coarse_iterations,
                    fine_iterations,
                    pyramid,
                    warm_iterations,
                    warm_start_batch,
                    fill_gap_deg,
                    filled_view_weight,
                    fill_check_rel,
                ],
                choose [fill_mode: FILL_MODES]
            );
        }
        if let Some(sub) = t.sub("sart")? {
            let p = &mut o.tomo_params.sart;
            fields!(sub, p, [iterations, relaxation], choose [order: SART_ORDERS], also ["bounds"]);
            if let Some(v) = sub.table.get("bounds") {
                p.bounds = sart_bounds(v).map_err(|why| sub.error("bounds", why))?;
            }
        }
        if let Some(sub) = t.sub("fbp")? {
            let p = &mut o.tomo_params.fbp;
            fields!(sub, p, [], choose [filter: FBP_FILTERS]);
        }
        if let Some(sub) = t.sub("paper")? {
            let p = &mut o.tomo_params.paper;
            fields!(sub, p, [angles, iterations, relaxation, sigma_px]);
        }
        if let Some(sub) = t.sub("abel")? {
            let p = &mut o.tomo_params.abel;
            fields!(sub, p, [alpha_rel, dr_bins, radius_mm]);
        }
        o.validate().map_err(|(k, why)| t.error(&k, why))?;
        Ok(o)
    }

    /// Chooses the displacement estimator by name (`farneback`, `dic`), keeping its parameters
    /// if it is the one already chosen, else with its defaults.
    pub fn set_flow_method(&mut self, name: &str) -> Result<()> {
        let m: flow::Method = name.parse()?;
        if m.name() != self.flow.name() {
            self.flow = m;
        }
        Ok(())
    }

    /// Chooses the reconstruction method by name (tomo::METHOD_NAMES).
    pub fn set_tomo_method(&mut self, name: &str) -> Result<()> {
        self.tomo = Some(name.parse()?);
        Ok(())
    }

    /// Checks every range; the error is `(key, reason)`, the key dotted as in `[processing]`
    /// (`farneback.pyr_scale`).
    pub fn validate(&self) -> std::result::Result<(), (String, String)> {
        fn stage<E: Into<Error>>(
            section: &str,
            r: std::result::Result<(), E>,
        ) -> std::result::Result<(), (String, String)> {
            r.map_err(|e| match e.into().into_param() {
                Ok((name, reason)) => (format!("{section}.{name}"), reason),
                Err(other) => (section.to_string(), other.to_string()),
            })
        }
        match &self.flow {
            flow::Method::Farneback(p) => stage("farneback", p.validate())?,
            // The windows are checked against the image size when the reference is read.
            flow::Method::Dic(p) => stage("dic", p.validate(usize::MAX, usize::MAX))?,
        }
        stage("refinement", self.refinement.validate())?;
        stage("field", self.field.validate())?;
        let t = &self.tomo_params;
        stage("tv", t.tv.validate())?;
        stage("sart", t.sart.validate())?;
        stage("paper", t.paper.validate())?;
        stage("abel", t.abel.validate())?;
        if !(self.threshold > 0.0 && self.threshold < 1.0) {
            return Err((
                "threshold".into(),
                format!("{} must lie strictly between 0 and 1", self.threshold),
            ));
        }
        if self.binning == 0 || self.binning > 16 {
            return Err(("binning".into(), format!("{} must be 1..16", self.binning)));
        }
        Ok(())
    }
}

/// A stage's parameter table read whole by its own `Deserialize` (absent keys keep their
/// defaults; unknown ones are refused).
fn sub_params<T: DeserializeOwned>(sub: &Table) -> Result<T> {
    let mut unknown = None;
    let value = toml::Value::Table(sub.table.clone());
    let p = match serde_ignored::deserialize(value, |path| unknown = Some(path.to_string())) {
        Ok(p) => p,
        Err(e) => {
            let e: toml::de::Error = e;
            // The decoder does not say which key it failed on: the first that fails alone is it.
            for (k, v) in sub.table {
                let one = toml::Value::Table(toml::Table::from_iter([(k.clone(), v.clone())]));
                if let Err(e) = T::deserialize(one) {
                    return Err(sub.error(k, format!("{}: {v}", e.message().trim())));
                }
            }
            return Err(Error::config(sub.path, &sub.name, e.message().trim()));
        }
    };
    match unknown {
        Some(k) => Err(sub.error(&k, "unknown key")),
        None => Ok(p),
    }
}

/// SART's bounds: `"sign"`, `"none"` or `[lo, hi]` in kg/m³.
fn sart_bounds(v: &toml::Value) -> std::result::Result<tomo::sart::Bounds, String> {
    use tomo::sart::Bounds;
    let range = |a: &toml::Value| a.as_float().or_else(|| a.as_integer().map(|i| i as f64));
    match v {
        toml::Value::String(s) if s == "sign" => Ok(Bounds::Sign),
        toml::Value::String(s) if s == "none" => Ok(Bounds::None),
        toml::Value::Array(a) if a.len() == 2 => match (range(&a[0]), range(&a[1])) {
            (Some(lo), Some(hi)) if lo.is_finite() && hi.is_finite() && lo < hi => Ok(Bounds::Range(lo, hi)),
            _ => Err(format!("{v} must be [lo, hi] in kg/m³ with lo < hi")),
        },
        other => Err(format!("{other} is not one of \"sign\", \"none\", [lo, hi] (kg/m³)")),
    }
}

/// A parameter error renamed to the key it was read from.
fn rename(e: Error, key: &str) -> Error {
    match e.into_param() {
        Ok((_, reason)) => Error::param(key, reason),
        Err(other) => other,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `[processing]` holding `text`, read as rig.toml's.
    fn read(text: &str) -> Result<RunOptions> {
        let doc: toml::Table = toml::from_str(&format!("[processing]\n{text}")).unwrap();
        RunOptions::from_processing(doc["processing"].as_table(), Path::new("rig.toml"))
    }

    #[test]
    fn processing_table_overrides_defaults_and_rejects_typos() {
        let o = read("threshold = 0.3\nflow_method = \"dic\"").unwrap();
        assert_eq!(o.threshold, 0.3);
        assert_eq!(o.flow, flow::Method::Dic(flow::DicParams::default()));
        assert!(o.pictures);
        let e = read("treshold = 0.3").unwrap_err().to_string();
        assert!(e.contains("processing.treshold"), "{e}");
        assert!(read("threshold = 1.5").is_err());
    }

    #[test]
    fn the_field_corrections_are_on_unless_rig_toml_turns_them_off() {
        assert!(read("").unwrap().field_corrections);
        let o = read("[processing.field]\nenabled = false\nblock_px = 24").unwrap();
        assert!(!o.field_corrections);
        assert_eq!(o.field.block_px, 24);
        let e = read("[processing.field]\nenabled = \"no\"").unwrap_err();
        assert!(matches!(&e, Error::Config { key, .. } if key == "processing.field.enabled"), "{e:?}");
    }

    #[test]
    fn every_stage_takes_its_parameters_from_the_table() {
        let o = read(
            "tomo_method = \"sart\"\nrefine = \"band\"\n[processing.farneback]\nwinsize = 21\n\
             [processing.refinement]\nsteps = 5\n[processing.sart]\niterations = 4\n\
             [processing.tv]\nlambda_rel = 0.02\nfill_mode = \"stretch\"\n[processing.abel]\nradius_mm = 40\n\
             [processing.field]\nmax_roll_deg = 0.8\nblock_px = 24\n[processing.fbp]\nfilter = \"ram-lak\"",
        )
        .unwrap();
        assert_eq!(o.field.max_roll_deg, 0.8);
        assert_eq!(o.field.block_px, 24);
        assert_eq!(o.field.min_ncc, field::FieldParams::default().min_ncc);
        assert_eq!(o.tomo_params.tv.fill_mode, tomo::wedge::FillMode::Stretch);
        assert_eq!(o.tomo_params.fbp.filter, tomo::fbp::Filter::RamLak);
        let o2 = read("[processing.sart]\norder = \"sequential\"\nbounds = [0, 2.5]\n[processing.refinement]\nprior = \"charbonnier\"").unwrap();
        assert_eq!(o2.tomo_params.sart.order, tomo::sart::Order::Sequential);
        assert_eq!(o2.tomo_params.sart.bounds, tomo::sart::Bounds::Range(0.0, 2.5));
        assert_eq!(o2.refinement.prior, flow::refine::PriorShape::Charbonnier);
        assert_eq!(
            read("[processing.sart]\nbounds = \"none\"").unwrap().tomo_params.sart.bounds,
            tomo::sart::Bounds::None
        );
        let flow::Method::Farneback(f) = &o.flow else { panic!("farneback expected") };
        assert_eq!(f.winsize, 21);
        assert_eq!(f.levels, flow::FarnebackParams::default().levels);
        assert_eq!(o.refinement.steps, 5);
        assert_eq!(o.refine, Refine::Band);
        assert_eq!(o.tomo, Some(tomo::Method::Sart));
        assert_eq!(o.tomo_params.sart.iterations, 4);
        assert_eq!(o.tomo_params.tv.lambda_rel, 0.02);
        assert_eq!(o.tomo_params.abel.radius_mm, Some(40.0));
    }

    #[test]
    fn every_default_is_valid_and_every_enum_name_reads_back() {
        assert_eq!(RunOptions::default().validate(), Ok(()));
        for (name, v) in FILL_MODES {
            assert_eq!(
                read(&format!("[processing.tv]\nfill_mode = \"{name}\"")).unwrap().tomo_params.tv.fill_mode,
                *v
            );
            assert_eq!(name_of(FILL_MODES, v), *name);
        }
        for (name, v) in FBP_FILTERS {
            assert_eq!(
                read(&format!("[processing.fbp]\nfilter = \"{name}\"")).unwrap().tomo_params.fbp.filter,
                *v
            );
        }
    }

    #[test]
    fn bad_values_name_file_key_and_problem() {
        for (text, key) in [
            ("[processing.farneback]\npyr_scale = 1.5", "processing.farneback.pyr_scale"),
            ("[processing.farneback]\nwinsise = 15", "processing.farneback.winsise"),
            ("[processing.farneback]\nlevels = 2\nwinsize = -1", "processing.farneback.winsize"),
            ("[processing.refinement]\nspline_degree = 4", "processing.refinement.spline_degree"),
            ("[processing.tv]\niterations = -3", "processing.tv.iterations"),
            ("[processing.sart]\norder = 2", "processing.sart.order"),
            ("[processing.dic]\noverlap = 0.5", "processing.dic"),
            ("flow_method = \"lucas\"", "processing.flow_method"),
            ("tomo_method = \"art\"", "processing.tomo_method"),
            ("refine = \"half\"", "processing.refine"),
            ("binning = 0", "processing.binning"),
            ("tv = 3", "processing.tv"),
            ("[processing.field]\nblock_px = 2", "processing.field.block_px"),
            ("[processing.field]\nmin_ncc = 1.5", "processing.field.min_ncc"),
            ("[processing.field]\nmax_motion_px = 0", "processing.field.max_motion_px"),
            ("[processing.field]\nmax_masked_fraction = -0.1", "processing.field.max_masked_fraction"),
            ("[processing.field]\nblock = 16", "processing.field.block"),
            ("[processing.tv]\nfill_mode = \"wide\"", "processing.tv.fill_mode"),
            ("[processing.tv]\nhull_rel = 1.0", "processing.tv.hull_rel"),
            ("[processing.tv]\nlambda_rel = 0", "processing.tv.lambda_rel"),
            ("[processing.tv]\nsign = 2.0", "processing.tv.sign"),
            ("[processing.tv]\nfill_gap_deg = 200", "processing.tv.fill_gap_deg"),
            ("[processing.sart]\nrelaxation = 0", "processing.sart.relaxation"),
            ("[processing.sart]\norder = \"random\"", "processing.sart.order"),
            ("[processing.sart]\nbounds = [3, 1]", "processing.sart.bounds"),
            ("[processing.sart]\nbounds = \"positive\"", "processing.sart.bounds"),
            ("[processing.paper]\nangles = 1", "processing.paper.angles"),
            ("[processing.abel]\nradius_mm = -4", "processing.abel.radius_mm"),
            ("[processing.fbp]\nfilter = \"hann\"", "processing.fbp.filter"),
            ("[processing.refinement]\nprior = \"huber\"", "processing.refinement.prior"),
        ] {
            let e = read(text).unwrap_err().to_string();
            assert!(e.starts_with("rig.toml: ") && e.contains(key), "{text}: {e}");
        }
    }
}
