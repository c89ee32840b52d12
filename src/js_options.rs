//! The options of the JS API as serde types (camelCase, as JS spells them), with their defaults:
//! one definition that the wasm bindings parse and that native tests compare with the npm
//! package's `index.d.ts`. Pure serde, no wasm: the keys a type accepts come from serde itself
//! ([`field_names`]), so a key list can never drift from the struct.

use serde::de::{self, Deserialize, Deserializer, Visitor};
use serde::Deserialize as DeriveDeserialize;

use crate::backend::BackendChoice;
use crate::metrics::EvalOptions;
use crate::optim::affine::FaceKind;
use crate::optim::{Method, RefineParams};

/// The method when `options.method` is not given (and the CLI's `--method` default).
pub const DEFAULT_METHOD: Method = Method::Rpg360;
/// The backend when `options.backend` is not given (and the CLI's `--backend` default).
pub const DEFAULT_BACKEND: BackendChoice = BackendChoice::Auto;
/// Cubemaps fused when a model runs (`rpg360 run`/`batch`, `estimateDepth`, the page) and
/// `views` is not given (issue 15, measured with `cargo bench --bench yaw_consistency` and
/// `--bench views`): two cubemaps made the depth of real panoramas 2–6× more consistent under a
/// turn and scored higher on every synthetic room, for twice the model passes; the third, tilted
/// one was less consistent than two on the real panoramas. Bring-your-own faces (`refine`,
/// `refineFaces`) default to as many views as faces given.
pub const DEFAULT_VIEWS: usize = 2;
/// Pixels above which a panorama is refused with TOO_LARGE (16384×8192, the largest accepted);
/// `options.maxPixels` can lower it.
pub const DEFAULT_MAX_PIXELS: usize = 16384 * 8192;

/// Solver parameters as JS spells them (`options.params`); unset ones keep METHOD.md's defaults.
#[derive(DeriveDeserialize, Default, Debug)]
#[serde(rename_all = "camelCase", deny_unknown_fields)]
pub struct ParamsJs {
    iterations: Option<[usize; 3]>,
    learning_rates: Option<[f32; 3]>,
    min_depth_m: Option<f32>,
    max_depth_m: Option<f32>,
    window: Option<usize>,
    neighbours: Option<usize>,
    sigma_texture: Option<f32>,
    sigma_spatial: Option<f32>,
    sigma_geometry: Option<f32>,
    alpha: Option<f32>,
    w_planar: Option<f32>,
    w_depth: Option<f32>,
    w_normal: Option<f32>,
    depth_lr_m: Option<f32>,
    normal_lr: Option<f32>,
    scale_lr: Option<f32>,
    camera_height_m: Option<f32>,
}

impl ParamsJs {
    /// The parameters with the given ones replaced.
    pub fn apply(self) -> RefineParams {
        let d = RefineParams::default();
        RefineParams {
            iterations: self.iterations.unwrap_or(d.iterations),
            learning_rates: self.learning_rates.unwrap_or(d.learning_rates),
            min_depth_m: self.min_depth_m.unwrap_or(d.min_depth_m),
            max_depth_m: self.max_depth_m.unwrap_or(d.max_depth_m),
            window: self.window.unwrap_or(d.window),
            neighbours: self.neighbours.unwrap_or(d.neighbours),
            sigma_texture: self.sigma_texture.unwrap_or(d.sigma_texture),
            sigma_spatial: self.sigma_spatial.unwrap_or(d.sigma_spatial),
            sigma_geometry: self.sigma_geometry.unwrap_or(d.sigma_geometry),
            alpha: self.alpha.unwrap_or(d.alpha),
            w_planar: self.w_planar.unwrap_or(d.w_planar),
            w_depth: self.w_depth.unwrap_or(d.w_depth),
            w_normal: self.w_normal.unwrap_or(d.w_normal),
            depth_lr_m: self.depth_lr_m.unwrap_or(d.depth_lr_m),
            normal_lr: self.normal_lr.unwrap_or(d.normal_lr),
            scale_lr: self.scale_lr.unwrap_or(d.scale_lr),
            camera_height_m: self.camera_height_m.or(d.camera_height_m),
            ..d
        }
    }
}

/// The options of `estimateDepth` and `refineFacesWith` that the wasm module reads (the npm
/// wrapper adds its own: `onProgress`, `signal`, `url`, `fetch`, …).
#[derive(DeriveDeserialize, Default, Debug)]
#[serde(rename_all = "camelCase", deny_unknown_fields)]
pub struct OptionsJs {
    /// "naive", "seam" or "rpg360".
    pub method: Option<String>,
    /// Cube face size in pixels.
    pub face_size: Option<usize>,
    /// "auto", "webgpu" or "cpu".
    pub backend: Option<String>,
    /// Facts of a model the manifest does not know (read by the bindings as a JS object).
    pub facts: Option<de::IgnoredAny>,
    /// Solver parameters.
    pub params: Option<ParamsJs>,
    /// Refuse panoramas with more pixels.
    pub max_pixels: Option<usize>,
    /// The model and the solver see the panorama at most this wide (default 1536).
    pub working_width: Option<usize>,
    /// What the depth faces hold: "metric", "relative" or "disparity" (`refineFacesWith`: the
    /// given faces, default metric; `estimateDepth`: overrides the model's output meaning).
    pub face_kind: Option<String>,
    /// Cubemaps fused into one optimisation (1, 2 or 3; issue 15): [`RefineParams::views`].
    pub views: Option<usize>,
}

/// [`OptionsJs`] checked: what `estimateDepth` and `refineFacesWith` run with (except the model
/// facts, which the bindings read from the JS object itself).
#[derive(Clone, Debug)]
pub struct CheckedOptions {
    /// The method.
    pub method: Method,
    /// Cube face size in pixels (None: width / 4).
    pub face_size: Option<usize>,
    /// Which solver backend.
    pub backend: BackendChoice,
    /// Solver parameters, validated.
    pub params: RefineParams,
    /// Panoramas with more pixels are TOO_LARGE.
    pub max_pixels: usize,
    /// The model and the solver see the panorama at most this wide.
    pub working_width: usize,
    /// What the depth faces hold, when given.
    pub face_kind: Option<FaceKind>,
    /// Whether `options.facts` was given.
    pub has_facts: bool,
    /// `options.views` when given (checked: 1..=3); `params.views` holds it too, or
    /// [`DEFAULT_VIEWS`] (`estimateDepth`'s default: `refineFacesWith` counts the faces instead).
    pub views: Option<usize>,
}

impl OptionsJs {
    /// Checks the values (the keys were checked before serde read them, [`unknown_key`]). Every
    /// failure is a BAD_OPTION whose message names the option. Pure: the wasm bindings and the
    /// native fuzz target (`fuzz/fuzz_targets/js_options.rs`, through [`options_from_json`]) run
    /// the same code.
    pub fn check(self) -> Result<CheckedOptions, String> {
        let method = match self.method.as_deref() {
            None => DEFAULT_METHOD,
            Some(m) => m.parse().map_err(|e: String| format!("options.method: {e}"))?,
        };
        let backend = match self.backend.as_deref() {
            None => DEFAULT_BACKEND,
            Some(b) => b.parse().map_err(|e: String| format!("options.backend: {e}"))?,
        };
        let mut params = self.params.unwrap_or_default().apply();
        if let Some(views) = self.views {
            if !(1..=crate::geometry::MAX_VIEWS).contains(&views) {
                return Err(format!(
                    "options.views must be 1 (the paper's cubemap), 2 (plus one turned 45°) or 3 (plus one tilted), not {views}"
                ));
            }
        }
        params.views = self.views.unwrap_or(DEFAULT_VIEWS);
        params.validate().map_err(|e| format!("options.params: {e}"))?;
        if self.face_size == Some(0) {
            return Err("options.faceSize must be a positive number of pixels".into());
        }
        let face_kind = match self.face_kind.as_deref() {
            None => None,
            Some(k) => Some(k.parse().map_err(|e: String| format!("options.faceKind: {e}"))?),
        };
        let working_width = self.working_width.unwrap_or(crate::geometry::scale::DEFAULT_WORKING_WIDTH);
        if working_width < 16 || working_width % 2 != 0 {
            return Err(format!(
                "options.workingWidth must be an even number of pixels, at least 16 (e.g. 1536), not {working_width}"
            ));
        }
        Ok(CheckedOptions {
            method,
            face_size: self.face_size,
            backend,
            params,
            max_pixels: self.max_pixels.unwrap_or(DEFAULT_MAX_PIXELS),
            working_width,
            face_kind,
            has_facts: self.facts.is_some(),
            views: self.views,
        })
    }
}

/// The options of `estimateDepth` given as JSON, read as the wasm bindings read the JS object:
/// unknown keys of `options` and `options.params` refused by name, then serde, then
/// [`OptionsJs::check`]. `null` is no options. Used natively by the fuzz target and tests.
pub fn options_from_json(json: &str) -> Result<CheckedOptions, String> {
    let value: serde_json::Value = serde_json::from_str(json).map_err(|e| format!("options: {e}"))?;
    if value.is_null() {
        return OptionsJs::default().check();
    }
    if let Some(obj) = value.as_object() {
        if let Some(m) = unknown_key("options", obj.keys().map(String::as_str), field_names::<OptionsJs>()) {
            return Err(m);
        }
        if let Some(params) = obj.get("params").and_then(|p| p.as_object()) {
            let keys = params.keys().map(String::as_str);
            if let Some(m) = unknown_key("options.params", keys, field_names::<ParamsJs>()) {
                return Err(m);
            }
        }
    }
    let raw: OptionsJs = serde_json::from_value(value).map_err(|e| format!("options: {e}"))?;
    raw.check()
}

/// The options of `evaluateDepth`.
#[derive(DeriveDeserialize, Default, Debug)]
#[serde(rename_all = "camelCase", deny_unknown_fields)]
pub struct EvalOptionsJs {
    max_depth_m: Option<f32>,
    crop_fraction: Option<f32>,
    median_align: Option<bool>,
}

impl EvalOptionsJs {
    /// The evaluation options with the given ones replaced.
    pub fn apply(self) -> EvalOptions {
        let d = EvalOptions::default();
        EvalOptions {
            max_depth_m: self.max_depth_m.unwrap_or(d.max_depth_m),
            crop_fraction: self.crop_fraction.unwrap_or(d.crop_fraction),
            median_align: self.median_align.unwrap_or(d.median_align),
            ..d
        }
    }
}

/// The keys of the model facts (`options.facts`), parsed by hand because their values are
/// checked one by one.
pub const FACT_KEYS: [&str; 6] = ["inputMultiple", "inputSize", "inputScale", "inputMean", "inputStd", "outputMeaning"];

/// The field names (as serde spells them, renames applied) of a struct that derives
/// `Deserialize`: serde hands them to `deserialize_struct`, which this deserializer records.
pub fn field_names<'de, T: Deserialize<'de>>() -> &'static [&'static str] {
    struct Probe<'a>(&'a mut &'static [&'static str]);
    #[derive(Debug)]
    struct Stop;
    impl std::fmt::Display for Stop {
        fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("field probe")
        }
    }
    impl std::error::Error for Stop {}
    impl de::Error for Stop {
        fn custom<M: std::fmt::Display>(_: M) -> Self {
            Stop
        }
    }
    impl<'de> Deserializer<'de> for Probe<'_> {
        type Error = Stop;
        fn deserialize_any<V: Visitor<'de>>(self, _: V) -> Result<V::Value, Stop> {
            Err(Stop)
        }
        fn deserialize_struct<V: Visitor<'de>>(
            self,
            _: &'static str,
            fields: &'static [&'static str],
            _: V,
        ) -> Result<V::Value, Stop> {
            *self.0 = fields;
            Err(Stop)
        }
        serde::forward_to_deserialize_any! {
            bool i8 i16 i32 i64 i128 u8 u16 u32 u64 u128 f32 f64 char str string bytes byte_buf option unit
            unit_struct newtype_struct seq tuple tuple_struct map enum identifier ignored_any
        }
    }
    let mut fields: &'static [&'static str] = &[];
    let _ = T::deserialize(Probe(&mut fields));
    fields
}

/// The first key that `known` does not list, with the message that names it.
pub fn unknown_key<'k>(what: &str, keys: impl IntoIterator<Item = &'k str>, known: &[&str]) -> Option<String> {
    keys.into_iter()
        .find(|k| !known.contains(k))
        .map(|k| format!("{what}.{k} is not an option (known: {})", known.join(", ")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn field_names_come_from_serde() {
        assert_eq!(
            field_names::<OptionsJs>(),
            ["method", "faceSize", "backend", "facts", "params", "maxPixels", "workingWidth", "faceKind", "views"]
        );
        assert_eq!(field_names::<EvalOptionsJs>(), ["maxDepthM", "cropFraction", "medianAlign"]);
        let params = field_names::<ParamsJs>();
        assert_eq!(params.len(), 17);
        assert!(params.contains(&"cameraHeightM") && params.contains(&"learningRates"));
        assert_eq!(
            unknown_key("options", ["method", "methd"], field_names::<OptionsJs>()).as_deref().map(|m| &m[..15]),
            Some("options.methd i")
        );
        assert_eq!(unknown_key("options", ["method"], field_names::<OptionsJs>()), None);
    }

    #[test]
    fn options_from_json_checks_keys_and_values() {
        let o = options_from_json(r#"{"method": "seam", "faceSize": 64, "params": {"window": 5}}"#).unwrap();
        assert_eq!((o.method, o.face_size, o.params.window), (Method::Seam, Some(64), 5));
        assert_eq!(options_from_json("null").unwrap().max_pixels, DEFAULT_MAX_PIXELS);
        assert_eq!(options_from_json("null").unwrap().params.views, DEFAULT_VIEWS);
        assert_eq!(options_from_json("null").unwrap().views, None);
        assert_eq!(options_from_json(r#"{"views": 2}"#).unwrap().params.views, 2);
        for (json, text) in [
            (r#"{"methd": "seam"}"#, "options.methd is not an option"),
            (r#"{"params": {"windw": 5}}"#, "options.params.windw is not an option"),
            (r#"{"params": {"window": 4}}"#, "window"),
            (r#"{"backend": "tpu"}"#, "tpu"),
            (r#"{"faceSize": 0}"#, "faceSize"),
            (r#"{"faceKind": "inverse"}"#, "faceKind"),
            (r#"{"views": 4}"#, "options.views must be 1"),
            (r#"{"views": 0}"#, "options.views must be 1"),
            (r#"{"faceSize": -3}"#, "options:"),
            ("[1, 2]", "options:"),
            ("{", "options:"),
        ] {
            let e = options_from_json(json).unwrap_err();
            assert!(e.contains(text), "{json}: {e}");
        }
    }
}
