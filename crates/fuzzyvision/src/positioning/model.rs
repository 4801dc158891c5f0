//! The positioning model: preprocessing + two eigenspaces + B-spline controllers, params → fit → predict.
//!
//! A [`PositioningModel`] holds one or two *levels*. Each level has a
//! translation stage (eigenspace of the translation vectors, controllers for
//! x and y) and a rotation stage (eigenspace of the centre-shifted vectors,
//! controllers for `L_a` and `L_b`, see [`super::angle`]).
//!
//! **Translation targets.** The controllers learn the translation in the
//! *gripper's* frame, `u = R(−α)·(x, y)`: that is what the hand camera sees
//! directly (the part's displacement in the image does not turn with α). The
//! offset in the part's frame is rebuilt as `(x, y) = R(α̂)·û` with the
//! estimated angle. Offsets are canonical: the angle in `(−S/2, S/2]` and the
//! translation in the frame of that nearest symmetric grasp pose.
//!
//! **Hierarchy** ([`FineStage`]): a second level trained only on the samples
//! near the optimum; at prediction the coarse level's estimate decides the
//! region, and inside the fine region the fine level's estimate is used.
//!
//! ```no_run
//! # fn main() -> fuzzyvision::positioning::Result<()> {
//! use fuzzyvision::positioning::{PositioningModel, TrainingSample};
//! # let samples: Vec<TrainingSample> = Vec::new();
//! # let image = image::RgbImage::new(192, 156);
//! let model = PositioningModel::params(90.0).fit(&samples)?;
//! let offset = model.predict(&image)?;      // gripper offset from the grasp pose
//! let command = offset.correction();        // the motion to command
//! # Ok(()) }
//! ```

use image::RgbImage;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::angle::{decode_angle, encode_angle, AngleCode};
use super::plan::check_symmetry;
use super::preprocess::{ImageVectors, Preprocess};
use super::{wrap_angle, Offset, PositioningError, Result};
use crate::bspline::{Controller, ControllerParams};
use crate::eigenspace::Eigenspace;

/// The file format tag written into every model.
pub const MODEL_FORMAT: &str = "fuzzyvision-positioning/1";

/// One training image with the gripper offset at which it was taken.
#[derive(Debug, Clone)]
pub struct TrainingSample {
    /// The hand-camera image.
    pub image: RgbImage,
    /// The gripper's offset from the optimal grasp pose.
    pub offset: Offset,
    /// The part's position in the image, pixels, if known.
    pub part_px: Option<(f64, f64)>,
}

/// The fine stage of the hierarchy: trained on the samples with
/// `|x|, |y| ≤ range_mm` and `|α| ≤ angle_range_deg`, used when the coarse
/// estimate falls in that region.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FineStage {
    /// Translation half-width of the fine region, mm.
    pub range_mm: f64,
    /// Angle half-width of the fine region, degrees.
    pub angle_range_deg: f64,
    /// Principal components of the fine level's eigenspaces (`None`: as the coarse level).
    #[serde(default)]
    pub components: Option<usize>,
}

/// Where the coarse level's translation comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TranslationSource {
    /// The paper's: controllers on the translation eigenspace.
    #[default]
    Eigenspace,
    /// Controllers on the located part position in the image (pixels, from
    /// the clipping step): a learned, calibration-free map from the region of
    /// interest's position to the gripper offset — the coarse "which region"
    /// stage of the hierarchy.
    Position,
}

/// How a [`PositioningModel`] is fitted.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PositioningParams {
    /// The part's rotational symmetry, degrees.
    pub symmetry_deg: f64,
    /// Image preprocessing.
    pub preprocess: Preprocess,
    /// Principal components (controller inputs) per eigenspace.
    pub components: usize,
    /// Controller structure and training.
    pub controller: ControllerParams,
    /// Optional fine stage (hierarchy).
    pub fine: Option<FineStage>,
    /// The coarse level's translation source.
    pub coarse_translation: TranslationSource,
}

impl PositioningParams {
    /// Sets the coarse translation source.
    pub fn coarse_translation(mut self, source: TranslationSource) -> Self {
        self.coarse_translation = source;
        self
    }

    /// Sets the preprocessing.
    pub fn preprocess(mut self, preprocess: Preprocess) -> Self {
        self.preprocess = preprocess;
        self
    }

    /// Sets the number of components.
    pub fn components(mut self, components: usize) -> Self {
        self.components = components;
        self
    }

    /// Sets the controller parameters.
    pub fn controller(mut self, controller: ControllerParams) -> Self {
        self.controller = controller;
        self
    }

    /// Adds a fine stage.
    pub fn fine(mut self, fine: Option<FineStage>) -> Self {
        self.fine = fine;
        self
    }

    /// Fits a model to the samples (at least `components + 1`, all of one size).
    pub fn fit(&self, samples: &[TrainingSample]) -> Result<PositioningModel> {
        check_symmetry(self.symmetry_deg)?;
        self.preprocess.validate()?;
        if self.components == 0 || self.components > 6 {
            return Err(PositioningError::InvalidParameter(format!(
                "components must be 1..=6, got {}",
                self.components
            )));
        }
        if samples.len() < self.components + 1 {
            return Err(PositioningError::TooFewSamples {
                samples: samples.len(),
                needed: self.components + 1,
            });
        }
        let size = samples[0].image.dimensions();
        for s in samples {
            if s.image.dimensions() != size {
                return Err(PositioningError::ImageSize {
                    expected: size,
                    found: s.image.dimensions(),
                });
            }
            if !s.offset.is_finite() {
                return Err(PositioningError::NonFinite("training offset".into()));
            }
        }
        let vectors: Vec<ImageVectors> = samples
            .par_iter()
            .map(|s| self.preprocess.image_vectors(&s.image, s.part_px))
            .collect::<Result<_>>()?;
        let offsets: Vec<Offset> = samples.iter().map(|s| s.offset).collect();
        let all: Vec<usize> = (0..samples.len()).collect();
        let coarse = Level::fit(self, self.coarse_translation, &vectors, &offsets, &all)?;
        let fine = match self.fine {
            None => None,
            Some(f) => {
                if !(f.range_mm.is_finite()
                    && f.range_mm > 0.0
                    && f.angle_range_deg.is_finite()
                    && f.angle_range_deg > 0.0)
                {
                    return Err(PositioningError::InvalidParameter(
                        "fine stage ranges must be positive".into(),
                    ));
                }
                let near: Vec<usize> = offsets
                    .iter()
                    .enumerate()
                    .filter(|(_, o)| {
                        let c = canonical(o, self.symmetry_deg);
                        c.x_mm.abs() <= f.range_mm + 1e-9
                            && c.y_mm.abs() <= f.range_mm + 1e-9
                            && c.angle_deg.abs() <= f.angle_range_deg + 1e-9
                    })
                    .map(|(i, _)| i)
                    .collect();
                if near.len() < self.components + 1 {
                    return Err(PositioningError::TooFewSamples {
                        samples: near.len(),
                        needed: self.components + 1,
                    });
                }
                let mut fine_params = self.clone();
                if let Some(k) = f.components {
                    if k == 0 || k > 6 || near.len() < k + 1 {
                        return Err(PositioningError::InvalidParameter(format!(
                            "fine components must be 1..=6 and below the {} fine samples, got {k}",
                            near.len()
                        )));
                    }
                    fine_params.components = k;
                }
                Some((
                    f,
                    Level::fit(
                        &fine_params,
                        TranslationSource::Eigenspace,
                        &vectors,
                        &offsets,
                        &near,
                    )?,
                ))
            }
        };
        Ok(PositioningModel {
            format: MODEL_FORMAT.to_string(),
            symmetry_deg: self.symmetry_deg,
            image_width: size.0,
            image_height: size.1,
            preprocess: self.preprocess.clone(),
            coarse,
            fine,
        })
    }
}

/// The canonical form of an offset for symmetry `S`: the angle in
/// `(−S/2, S/2]`, the translation in the frame of that symmetric grasp pose.
pub fn canonical(offset: &Offset, symmetry_deg: f64) -> Offset {
    let wrapped = wrap_angle(offset.angle_deg, symmetry_deg);
    let turn = offset.angle_deg - wrapped; // k·S
    Offset::new(0.0, 0.0, -turn).compose(offset)
}

/// One eigenspace with its controllers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stage {
    /// The eigenspace of this stage's image vectors.
    pub eigenspace: Eigenspace,
    /// The controllers: `[x, y]` (gripper-frame translation, mm) for the
    /// translation stage, `[L_a, L_b]` for the rotation stage.
    pub controllers: Vec<Controller>,
}

impl Stage {
    fn fit(
        params: &PositioningParams,
        vectors: &[Vec<f32>],
        targets: &[Vec<f64>],
    ) -> Result<Stage> {
        let eigenspace = Eigenspace::params(params.components).fit(vectors)?;
        let coords: Vec<Vec<f64>> = vectors
            .iter()
            .map(|v| eigenspace.project(v))
            .collect::<Result<_>>()?;
        let controllers = targets
            .iter()
            .map(|t| params.controller.train(&coords, t))
            .collect::<Result<Vec<_>>>()?;
        Ok(Stage {
            eigenspace,
            controllers,
        })
    }

    fn eval(&self, vector: &[f32]) -> Result<(Vec<f64>, Vec<f64>)> {
        let coords = self.eigenspace.project(vector)?;
        let out = self.controllers.iter().map(|c| c.eval(&coords)).collect();
        Ok((coords, out))
    }
}

/// The translation stage of a level.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Translation {
    /// Controllers `[x, y]` on the translation eigenspace.
    Eigenspace(Stage),
    /// Controllers `[x, y]` on the part's image position (pixels).
    Position(Vec<Controller>),
}

impl Translation {
    /// The eigenspace stage, if this is one.
    pub fn stage(&self) -> Option<&Stage> {
        match self {
            Translation::Eigenspace(s) => Some(s),
            Translation::Position(_) => None,
        }
    }

    /// The two controllers (x, y).
    pub fn controllers(&self) -> &[Controller] {
        match self {
            Translation::Eigenspace(s) => &s.controllers,
            Translation::Position(c) => c,
        }
    }
}

/// A translation stage and a rotation stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Level {
    /// Controllers for the gripper-frame translation.
    pub translation: Translation,
    /// Controllers for the angle code, on centre-shifted vectors.
    pub rotation: Stage,
}

impl Level {
    fn fit(
        params: &PositioningParams,
        source: TranslationSource,
        vectors: &[ImageVectors],
        offsets: &[Offset],
        subset: &[usize],
    ) -> Result<Level> {
        let s = params.symmetry_deg;
        let r_vecs: Vec<Vec<f32>> = subset
            .iter()
            .map(|&i| vectors[i].rotation.clone())
            .collect();
        let mut ux = Vec::with_capacity(subset.len());
        let mut uy = Vec::with_capacity(subset.len());
        let mut la = Vec::with_capacity(subset.len());
        let mut lb = Vec::with_capacity(subset.len());
        for &i in subset {
            let o = offsets[i];
            let (sn, cs) = (-o.angle_deg).to_radians().sin_cos();
            ux.push(cs * o.x_mm - sn * o.y_mm);
            uy.push(sn * o.x_mm + cs * o.y_mm);
            let code = encode_angle(o.angle_deg, s);
            la.push(code.la);
            lb.push(code.lb);
        }
        let translation = match source {
            TranslationSource::Eigenspace => {
                let t_vecs: Vec<Vec<f32>> = subset
                    .iter()
                    .map(|&i| vectors[i].translation.clone())
                    .collect();
                Translation::Eigenspace(Stage::fit(params, &t_vecs, &[ux, uy])?)
            }
            TranslationSource::Position => {
                let inputs: Vec<Vec<f64>> = subset
                    .iter()
                    .map(|&i| vec![vectors[i].part_px.0, vectors[i].part_px.1])
                    .collect();
                Translation::Position(vec![
                    params.controller.train(&inputs, &ux)?,
                    params.controller.train(&inputs, &uy)?,
                ])
            }
        };
        Ok(Level {
            translation,
            rotation: Stage::fit(params, &r_vecs, &[la, lb])?,
        })
    }

    fn estimate(&self, v: &ImageVectors, symmetry_deg: f64) -> Result<Offset> {
        let u = match &self.translation {
            Translation::Eigenspace(stage) => stage.eval(&v.translation)?.1,
            Translation::Position(c) => {
                let p = [v.part_px.0, v.part_px.1];
                c.iter().map(|c| c.eval(&p)).collect()
            }
        };
        let (_, l) = self.rotation.eval(&v.rotation)?;
        let angle = decode_angle(AngleCode { la: l[0], lb: l[1] }, symmetry_deg);
        let (sn, cs) = angle.to_radians().sin_cos();
        let o = Offset::new(cs * u[0] - sn * u[1], sn * u[0] + cs * u[1], angle);
        if !o.is_finite() {
            return Err(PositioningError::NonFinite("offset estimate".into()));
        }
        Ok(o)
    }

    fn validate(&self, dim: usize) -> Result<()> {
        if let Translation::Position(c) = &self.translation {
            if c.len() != 2
                || c.iter().any(|c| {
                    c.inputs() != 2
                        || c.de_boor().iter().any(|v| !v.is_finite())
                        || c.de_boor().len()
                            != c.bases().iter().map(|b| b.terms()).product::<usize>()
                })
            {
                return Err(PositioningError::InvalidParameter(
                    "position controllers need two inputs and two outputs".into(),
                ));
            }
        }
        let stages: Vec<&Stage> = self
            .translation
            .stage()
            .into_iter()
            .chain(std::iter::once(&self.rotation))
            .collect();
        for (stage, outputs) in stages.into_iter().map(|s| (s, 2)) {
            stage.eigenspace.validate()?;
            if stage.eigenspace.dim() != dim {
                return Err(PositioningError::DimensionMismatch {
                    expected: dim,
                    found: stage.eigenspace.dim(),
                });
            }
            if stage.controllers.len() != outputs {
                return Err(PositioningError::InvalidParameter(
                    "a stage needs exactly two controllers".into(),
                ));
            }
            for c in &stage.controllers {
                if c.inputs() != stage.eigenspace.components()
                    || c.de_boor().iter().any(|v| !v.is_finite())
                    || c.de_boor().len() != c.bases().iter().map(|b| b.terms()).product::<usize>()
                {
                    return Err(PositioningError::InvalidParameter(
                        "controller does not match its eigenspace".into(),
                    ));
                }
            }
        }
        Ok(())
    }
}

/// A trained positioning model (serde: the controller file of the CLI).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PositioningModel {
    format: String,
    symmetry_deg: f64,
    image_width: u32,
    image_height: u32,
    preprocess: Preprocess,
    coarse: Level,
    fine: Option<(FineStage, Level)>,
}

impl PositioningModel {
    /// Default parameters for symmetry `symmetry_deg`: the paper's
    /// preprocessing (intensity), 3 components, 4 quadratic terms per input,
    /// no fine stage.
    pub fn params(symmetry_deg: f64) -> PositioningParams {
        PositioningParams {
            symmetry_deg,
            preprocess: Preprocess::default(),
            components: 3,
            controller: ControllerParams::default(),
            fine: None,
            coarse_translation: TranslationSource::Eigenspace,
        }
    }

    /// The recommended parameters (measured in the Table-2 benchmark): the
    /// foreground channel (HSI saturation silhouette, independent of light,
    /// shadows and hue), part location from that silhouette, coarse
    /// translation from the located position, 3 components, 4 quadratic
    /// terms. Needs a coloured part on a low-saturation table; otherwise use
    /// [`PositioningModel::params`] (the paper's intensity images).
    pub fn recommended(symmetry_deg: f64) -> PositioningParams {
        PositioningModel::params(symmetry_deg)
            .preprocess(Preprocess {
                channels: vec![super::preprocess::Channel::Foreground],
                foreground: super::preprocess::Foreground::saturation(),
                ..Preprocess::default()
            })
            .coarse_translation(TranslationSource::Position)
    }

    /// The part symmetry, degrees.
    pub fn symmetry_deg(&self) -> f64 {
        self.symmetry_deg
    }

    /// The image size the model was trained on, (width, height) pixels.
    pub fn image_size(&self) -> (u32, u32) {
        (self.image_width, self.image_height)
    }

    /// The preprocessing parameters.
    pub fn preprocess(&self) -> &Preprocess {
        &self.preprocess
    }

    /// The coarse (or only) level.
    pub fn coarse(&self) -> &Level {
        &self.coarse
    }

    /// The fine level and its region, if trained.
    pub fn fine(&self) -> Option<&(FineStage, Level)> {
        self.fine.as_ref()
    }

    /// The estimated offset of the gripper from the grasp pose (canonical,
    /// angle in `(−S/2, S/2]`), using the fallback part location.
    pub fn predict(&self, image: &RgbImage) -> Result<Offset> {
        self.predict_with_position(image, None)
    }

    /// As [`PositioningModel::predict`], with the part's position in the
    /// image (pixels) if known, e.g. from the recogniser.
    pub fn predict_with_position(
        &self,
        image: &RgbImage,
        part_px: Option<(f64, f64)>,
    ) -> Result<Offset> {
        if image.dimensions() != (self.image_width, self.image_height) {
            return Err(PositioningError::ImageSize {
                expected: (self.image_width, self.image_height),
                found: image.dimensions(),
            });
        }
        let v = self.preprocess.image_vectors(image, part_px)?;
        let coarse = self.coarse.estimate(&v, self.symmetry_deg)?;
        if let Some((region, fine)) = &self.fine {
            if coarse.x_mm.abs() <= region.range_mm
                && coarse.y_mm.abs() <= region.range_mm
                && coarse.angle_deg.abs() <= region.angle_range_deg
            {
                return fine.estimate(&v, self.symmetry_deg);
            }
        }
        Ok(coarse)
    }

    /// The model from its JSON text, checked for consistency.
    pub fn from_json(text: &str) -> Result<Self> {
        let model: PositioningModel = serde_json::from_str(text)
            .map_err(|e| PositioningError::Format(format!("not a positioning model: {e}")))?;
        model.validate()?;
        Ok(model)
    }

    /// The model as JSON text.
    pub fn to_json(&self) -> String {
        serde_json::to_string(self).expect("a model always serialises")
    }

    /// Checks internal consistency (after reading a file).
    pub fn validate(&self) -> Result<()> {
        if self.format != MODEL_FORMAT {
            return Err(PositioningError::Format(format!(
                "unknown model format {:?} (expected {MODEL_FORMAT:?})",
                self.format
            )));
        }
        check_symmetry(self.symmetry_deg)?;
        self.preprocess.validate()?;
        if self.image_width < 8 || self.image_height < 8 {
            return Err(PositioningError::Format("image size too small".into()));
        }
        let f = self.preprocess.downsample;
        let dim = (self.image_width / f) as usize
            * (self.image_height / f) as usize
            * self.preprocess.channels.len();
        self.coarse.validate(dim)?;
        if let Some((region, fine)) = &self.fine {
            if !(region.range_mm.is_finite() && region.angle_range_deg.is_finite()) {
                return Err(PositioningError::NonFinite("fine region".into()));
            }
            fine.validate(dim)?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;

    /// A synthetic hand view: a bright rectangle (a "slat", 180° symmetric)
    /// on a grey table, rendered at `offset` with 2 px per mm, anti-aliased
    /// by supersampling.
    fn view(o: &Offset) -> RgbImage {
        let (w, h) = (64u32, 52u32);
        let px_per_mm = 2.0;
        // Part pose in the gripper (camera) frame = inverse of the offset.
        let p = o.inverse();
        let (s, c) = p.angle_deg.to_radians().sin_cos();
        RgbImage::from_fn(w, h, |x, y| {
            let mut acc = 0.0;
            for sy in 0..4 {
                for sx in 0..4 {
                    let gx = (x as f64 + (sx as f64 + 0.5) / 4.0 - 0.5 - (w as f64 - 1.0) / 2.0)
                        / px_per_mm;
                    let gy = (y as f64 + (sy as f64 + 0.5) / 4.0 - 0.5 - (h as f64 - 1.0) / 2.0)
                        / px_per_mm;
                    // Into the part frame.
                    let (dx, dy) = (gx - p.x_mm, gy - p.y_mm);
                    let (px, py) = (c * dx + s * dy, -s * dx + c * dy);
                    if px.abs() <= 6.0 && py.abs() <= 3.0 {
                        acc += 1.0;
                    }
                }
            }
            let v = 80.0 + 150.0 * acc / 16.0;
            Rgb([v as u8, v as u8, (v * 0.4) as u8])
        })
    }

    #[test]
    fn learns_offsets_of_a_synthetic_part_and_round_trips_json() {
        let mut samples = Vec::new();
        for i in -3..=3 {
            for j in -3..=3 {
                let o = Offset::new(i as f64, j as f64, 0.0);
                samples.push(TrainingSample {
                    image: view(&o),
                    offset: o,
                    part_px: None,
                });
            }
        }
        for a in (-80..=80).step_by(8) {
            let o = Offset::new(0.0, 0.0, a as f64);
            samples.push(TrainingSample {
                image: view(&o),
                offset: o,
                part_px: None,
            });
        }
        let model = PositioningModel::params(180.0).fit(&samples).unwrap();
        let truth = Offset::new(1.5, -1.0, 0.0);
        let est = model.predict(&view(&truth)).unwrap();
        assert!((est.x_mm - 1.5).abs() < 0.4, "{est:?}");
        assert!((est.y_mm + 1.0).abs() < 0.4, "{est:?}");
        let est = model.predict(&view(&Offset::new(0.0, 0.0, 20.0))).unwrap();
        assert!((est.angle_deg - 20.0).abs() < 4.0, "{est:?}");
        let back = PositioningModel::from_json(&model.to_json()).unwrap();
        let (a, b) = (
            back.predict(&view(&truth)).unwrap(),
            model.predict(&view(&truth)).unwrap(),
        );
        assert!((a.x_mm - b.x_mm).abs() < 1e-4 && (a.angle_deg - b.angle_deg).abs() < 1e-4);
        // Wrong size and corrupt files are errors.
        assert!(model.predict(&RgbImage::new(10, 10)).is_err());
        assert!(PositioningModel::from_json("{\"format\": 3}").is_err());
        let mut broken = model.clone();
        broken.image_width = 32;
        assert!(PositioningModel::from_json(&broken.to_json()).is_err());
    }

    #[test]
    fn fit_rejects_bad_training_sets() {
        let o = Offset::default();
        let s = |img: RgbImage, offset: Offset| TrainingSample {
            image: img,
            offset,
            part_px: None,
        };
        let p = PositioningModel::params(90.0);
        let few = vec![s(view(&o), o); 3];
        assert!(matches!(
            p.fit(&few),
            Err(PositioningError::TooFewSamples { .. })
        ));
        let mut mixed = vec![s(view(&o), o); 5];
        mixed.push(s(RgbImage::new(20, 20), o));
        assert!(matches!(
            p.fit(&mixed),
            Err(PositioningError::ImageSize { .. })
        ));
        let mut nan = vec![s(view(&o), o); 5];
        nan.push(s(view(&o), Offset::new(f64::NAN, 0.0, 0.0)));
        assert!(matches!(p.fit(&nan), Err(PositioningError::NonFinite(_))));
    }

    #[test]
    fn canonical_offsets_pick_the_nearest_symmetric_grasp() {
        let c = canonical(&Offset::new(1.0, 0.0, 95.0), 90.0);
        assert!((c.angle_deg - 5.0).abs() < 1e-9);
        // The gripper's physical pose is unchanged: the part frame turned by 90°.
        assert!(
            (c.x_mm - 0.0).abs() < 1e-9 && (c.y_mm + 1.0).abs() < 1e-9,
            "{c:?}"
        );
    }
}
