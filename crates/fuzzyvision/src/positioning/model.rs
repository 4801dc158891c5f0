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
use super::preprocess::{ImageVectors, Planes, Preprocess, Window};
use super::refine::{AngleRefinement, RefineParams, View};
use super::{wrap_angle, Offset, PositioningError, Result};
use crate::bspline::{Controller, ControllerParams};
use crate::eigenspace::{Eigenspace, Restricted};

fn check_finite(vectors: &[Vec<f32>]) -> Result<()> {
    if vectors.iter().flatten().any(|v| !v.is_finite()) {
        return Err(PositioningError::NonFinite("image vector".into()));
    }
    Ok(())
}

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

impl FineStage {
    /// Whether a (coarse) estimate lies in the fine region.
    pub fn contains(&self, o: &Offset) -> bool {
        o.x_mm.abs() <= self.range_mm
            && o.y_mm.abs() <= self.range_mm
            && o.angle_deg.abs() <= self.angle_range_deg
    }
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
    /// Occlusion-robust prediction (`None`: the plain projections).
    #[serde(default)]
    pub robust: Option<Robust>,
    /// The fine level's translation source (default: its eigenspace).
    #[serde(default)]
    pub fine_translation: TranslationSource,
    /// Sub-step angle refinement of the final estimate (`None`: off), see
    /// [`super::refine`]: trained on the fine level's samples (all samples
    /// without a fine stage).
    #[serde(default)]
    pub refine: Option<RefineParams>,
}

/// Occlusion-robust prediction: every eigenspace projection is an L1 fit
/// ([`Eigenspace::project_robust`]), and the part position used for the
/// centred rotation vector (and for the located-position translation) is
/// refined by aligning the image to the rotation eigenspace's
/// reconstruction of it — the L1 registration of the part's appearance to
/// what the training images predict, jointly with its eigenspace
/// coordinates (Black & Jepson's EigenTracking, with a translation warp).
///
/// Why: a cover, a neighbour or a clipped edge removes or adds a region of
/// the image. The centroid (a mean) and the least-squares projection move
/// in proportion to that region's *area*; L1 estimates move only by the
/// part of the region's *boundary* that competes with the part's own
/// visible outline, so as long as most of the outline is visible the
/// position and the coordinates are those of the unoccluded part.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Robust {
    /// IRLS iterations per projection.
    pub iterations: usize,
    /// Alignment (re-centring) iterations of the rotation vector.
    pub align_iterations: usize,
    /// `ε` of the L1 weights, relative to the vector's foreground level.
    pub epsilon: f64,
    /// Eigenspace components kept for the robust fit (at least the
    /// controllers' inputs): the reconstruction the image is compared with
    /// must be close for unoccluded pixels, so that only the occluded ones
    /// stand out. The controllers still see the first `components`.
    pub components: usize,
    /// Grid spacing of the pixels the coarse level's robust fit samples
    /// (1 = every pixel of the plane; 2 = every other row and column, 4×
    /// faster — the silhouette channels are smooth). The fine level, which
    /// decides the final pose, samples every pixel.
    #[serde(default = "one")]
    pub stride: usize,
    /// The final coordinates are a least-squares fit on the pixels whose
    /// residual after alignment is below `trim` times the vector's
    /// foreground level (weight tapering to 0 at twice that); 0 < trim.
    #[serde(default = "default_trim")]
    pub trim: f64,
    /// At most this many grid points per channel in the coarse level's
    /// window: its spacing widens beyond `stride` until the window fits (0:
    /// no limit; the fine level always samples every pixel). Bounds a step's
    /// cost for long parts, whose rotation eigenspace's support — the part
    /// swept through every angle — covers nearly the whole image (the
    /// 3-hole slat: 96 × 78 points at stride 2, 48 × 39 at the default).
    #[serde(default)]
    pub max_window: usize,
}

fn default_trim() -> f64 {
    0.5
}

fn one() -> usize {
    1
}

impl Default for Robust {
    fn default() -> Self {
        Self {
            iterations: 1,
            align_iterations: 8,
            epsilon: 0.05,
            components: 8,
            stride: 2,
            trim: default_trim(),
            max_window: 2500,
        }
    }
}

impl Robust {
    /// The parameters of the fine level: every pixel.
    fn fine(&self) -> Robust {
        Robust {
            stride: 1,
            max_window: 0,
            ..*self
        }
    }

    fn validate(&self) -> Result<()> {
        let ok = (1..=50).contains(&self.iterations)
            && self.align_iterations <= 50
            && (1..=32).contains(&self.components)
            && (1..=8).contains(&self.stride)
            && self.trim.is_finite()
            && self.trim > 0.0
            && self.epsilon.is_finite()
            && self.epsilon > 0.0
            && self.epsilon <= 10.0;
        if !ok {
            return Err(PositioningError::InvalidParameter(format!(
                "robust prediction needs 1..=50 iterations, at most 50 alignment iterations, 0 < epsilon <= 10, 1..=32 components, a stride of 1..=8 and trim > 0, got {self:?}"
            )));
        }
        Ok(())
    }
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

    /// Sets the fine level's translation source.
    pub fn fine_translation(mut self, source: TranslationSource) -> Self {
        self.fine_translation = source;
        self
    }

    /// Sets occlusion-robust prediction.
    pub fn robust(mut self, robust: Option<Robust>) -> Self {
        self.robust = robust;
        self
    }

    /// Sets the sub-step angle refinement (`None`: off).
    pub fn refine(mut self, refine: Option<RefineParams>) -> Self {
        self.refine = refine;
        self
    }

    /// Adds a fine stage.
    pub fn fine(mut self, fine: Option<FineStage>) -> Self {
        self.fine = fine;
        self
    }

    /// Fits a model to the samples (at least `components + 1`, all of one size).
    pub fn fit(&self, samples: &[TrainingSample]) -> Result<PositioningModel> {
        self.fit_with_fine_only(samples, &[])
    }

    /// As [`PositioningParams::fit`], where the samples marked in
    /// `fine_only` (same length as `samples`, or empty: none) train only the
    /// fine level, not the coarse one — e.g. extra near-optimum angles that
    /// sharpen the final estimate without shifting the coarse level's
    /// weighting towards the optimum.
    pub fn fit_with_fine_only(
        &self,
        samples: &[TrainingSample],
        fine_only: &[bool],
    ) -> Result<PositioningModel> {
        if !fine_only.is_empty() && fine_only.len() != samples.len() {
            return Err(PositioningError::InvalidParameter(format!(
                "fine-only marks: {} for {} samples",
                fine_only.len(),
                samples.len()
            )));
        }
        check_symmetry(self.symmetry_deg)?;
        self.preprocess.validate()?;
        if let Some(r) = &self.robust {
            r.validate()?;
        }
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
        let planes: Vec<Planes> = samples
            .par_iter()
            .map(|s| self.preprocess.planes(&s.image, s.part_px))
            .collect::<Result<_>>()?;
        let offsets: Vec<Offset> = samples.iter().map(|s| s.offset).collect();
        let all: Vec<usize> = (0..samples.len())
            .filter(|&i| !fine_only.get(i).copied().unwrap_or(false))
            .collect();
        if all.len() < self.components + 1 {
            return Err(PositioningError::TooFewSamples {
                samples: all.len(),
                needed: self.components + 1,
            });
        }
        let coarse = Level::fit(self, self.coarse_translation, &planes, &offsets, &all)?;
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
                fine_params.robust = self.robust.map(|r| r.fine());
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
                        self.fine_translation,
                        &planes,
                        &offsets,
                        &near,
                    )?,
                ))
            }
        };
        let refine = match &self.refine {
            None => None,
            Some(r) => {
                Some(self.fit_refinement(r, samples, &planes, &offsets, &all, &coarse, &fine)?)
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
            robust: self.robust,
            refine,
        })
    }

    /// Trains the angle refinement on the last level's samples within its
    /// fit range, at the part positions that level's prediction uses.
    #[allow(clippy::too_many_arguments)]
    fn fit_refinement(
        &self,
        params: &RefineParams,
        samples: &[TrainingSample],
        planes: &[Planes],
        offsets: &[Offset],
        all: &[usize],
        coarse: &Level,
        fine: &Option<(FineStage, Level)>,
    ) -> Result<AngleRefinement> {
        let in_range = |i: &usize| {
            canonical(&offsets[*i], self.symmetry_deg).angle_deg.abs()
                <= params.fit_range_deg + 1e-9
        };
        let (level, robust, subset): (&Level, Option<Robust>, Vec<usize>) = match fine {
            Some((f, level)) => (
                level,
                self.robust.map(|r| r.fine()),
                (0..samples.len())
                    .filter(|&i| f.contains(&canonical(&offsets[i], self.symmetry_deg)))
                    .filter(in_range)
                    .collect(),
            ),
            None => (
                coarse,
                self.robust,
                all.iter().copied().filter(in_range).collect(),
            ),
        };
        let pre = &self.preprocess;
        let own = refine_preprocess(pre, params);
        let fitted: Vec<(Option<Planes>, (f64, f64), f64)> = subset
            .par_iter()
            .map(|&i| {
                let at = match &robust {
                    Some(r) => align(&level.rotation, pre, &planes[i], planes[i].part_px, r)?.1,
                    None => planes[i].part_px,
                };
                let own_planes = match &own {
                    Some(p) => Some(p.planes(&samples[i].image, Some(planes[i].part_px))?),
                    None => None,
                };
                let angle = canonical(&offsets[i], self.symmetry_deg).angle_deg;
                Ok((own_planes, at, angle))
            })
            .collect::<Result<_>>()?;
        let views: Vec<View<'_>> = subset
            .iter()
            .zip(&fitted)
            .map(|(&i, (own_planes, at, angle))| View {
                planes: own_planes.as_ref().unwrap_or(&planes[i]),
                part: pre.to_plane_px(*at),
                angle_deg: *angle,
            })
            .collect();
        AngleRefinement::fit(params.clone(), &views)
    }
}

/// The preprocessing of the refinement's own channels, if they differ from the model's.
fn refine_preprocess(pre: &Preprocess, params: &RefineParams) -> Option<Preprocess> {
    (!params.channels.is_empty() && params.channels != pre.channels).then(|| Preprocess {
        channels: params.channels.clone(),
        ..pre.clone()
    })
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
    #[serde(skip)]
    window: Lazy<RobustWindow>,
}

impl Stage {
    /// Fits the eigenspace (`space_components` ≥ the controllers' inputs)
    /// and trains the controllers on the first `params.components`
    /// coordinates, which `coords` computes per vector.
    fn fit(
        params: &PositioningParams,
        vectors: &[Vec<f32>],
        space_components: usize,
        coords: impl Fn(&Eigenspace, &[f32]) -> Result<Vec<f64>> + Sync,
        targets: &[Vec<f64>],
    ) -> Result<Stage> {
        let eigenspace = Eigenspace::params(space_components).fit(vectors)?;
        let inputs: Vec<Vec<f64>> = vectors
            .par_iter()
            .map(|v| {
                let mut c = coords(&eigenspace, v)?;
                c.truncate(params.components);
                Ok(c)
            })
            .collect::<Result<_>>()?;
        let controllers = targets
            .iter()
            .map(|t| params.controller.train(&inputs, t))
            .collect::<Result<Vec<_>>>()?;
        Ok(Stage {
            eigenspace,
            controllers,
            window: Lazy::default(),
        })
    }

    /// The controllers' inputs: the first coordinates.
    fn inputs(&self) -> usize {
        self.controllers.first().map_or(0, |c| c.inputs())
    }

    fn outputs(&self, coords: &[f64]) -> Vec<f64> {
        let x = &coords[..self.inputs().min(coords.len())];
        self.controllers.iter().map(|c| c.eval(x)).collect()
    }

    fn eval(&self, vector: &[f32]) -> Result<(Vec<f64>, Vec<f64>)> {
        let coords = self.eigenspace.project(vector)?;
        let out = self.outputs(&coords);
        Ok((coords, out))
    }
}

/// The number of eigenspace components a stage keeps: the controllers'
/// inputs, or the robust fit's (more) components, below the sample count.
fn space_components(params: &PositioningParams, samples: usize) -> usize {
    match &params.robust {
        None => params.components,
        Some(r) => r
            .components
            .max(params.components)
            .min(samples.saturating_sub(1))
            .max(params.components),
    }
}

/// A stage's eigenspace prepared for robust fits of the rotation vector:
/// the bounding window (plane frame, 1 px margin) of the eigenspace's
/// support in every channel, and the basis restricted to it.
#[derive(Debug, Clone, PartialEq)]
pub struct RobustWindow {
    window: Window,
    restricted: Restricted,
}

impl RobustWindow {
    fn new(
        space: &Eigenspace,
        plane: (usize, usize),
        channels: usize,
        step: usize,
        max_window: usize,
    ) -> Result<Self> {
        let (w, h) = plane;
        let block = w * h;
        if block == 0 || space.dim() != block * channels {
            return Err(PositioningError::DimensionMismatch {
                expected: block * channels,
                found: space.dim(),
            });
        }
        let (mut x0, mut y0, mut x1, mut y1) = (w, h, 0, 0);
        for j in space.support() {
            let (x, y) = ((j % block) % w, (j % block) / w);
            (x0, y0, x1, y1) = (x0.min(x), y0.min(y), x1.max(x), y1.max(y));
        }
        if x0 > x1 {
            (x0, y0, x1, y1) = (0, 0, w - 1, h - 1);
        }
        let mut step = step.max(1);
        if max_window > 0 {
            // Widen the spacing until the window (with its margin) fits.
            let points = |s: usize| {
                let (a, b) = (x0.saturating_sub(s), y0.saturating_sub(s));
                let (c, d) = ((x1 + s).min(w - 1), (y1 + s).min(h - 1));
                ((c - a) / s + 1) * ((d - b) / s + 1)
            };
            while points(step) > max_window && step < 8 {
                step += 1;
            }
        }
        let (x0, y0) = (x0.saturating_sub(step), y0.saturating_sub(step));
        let (x1, y1) = ((x1 + step).min(w - 1), (y1 + step).min(h - 1));
        let window = Window {
            x0,
            y0,
            width: (x1 - x0) / step + 1,
            height: (y1 - y0) / step + 1,
            step,
        };
        let mut entries = Vec::with_capacity(window.width * window.height * channels);
        for c in 0..channels {
            for j in 0..window.height {
                let y = y0 + j * step;
                entries.extend((0..window.width).map(|i| c * block + y * w + x0 + i * step));
            }
        }
        Ok(Self {
            window,
            restricted: space.restricted(&entries)?,
        })
    }
}

/// Computed once, not serialised, equal to any other (a cache).
pub struct Lazy<T>(std::sync::OnceLock<T>);

impl<T> Default for Lazy<T> {
    fn default() -> Self {
        Lazy(std::sync::OnceLock::new())
    }
}

impl<T> Clone for Lazy<T> {
    fn clone(&self) -> Self {
        Lazy::default()
    }
}

impl<T> PartialEq for Lazy<T> {
    fn eq(&self, _: &Self) -> bool {
        true
    }
}

impl<T> std::fmt::Debug for Lazy<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("Lazy")
    }
}

impl Stage {
    fn robust_window(
        &self,
        plane: (usize, usize),
        channels: usize,
        robust: &Robust,
    ) -> Result<&RobustWindow> {
        // One model has one stride (`with_robust` starts a new cache).
        if let Some(w) = self.window.0.get() {
            return Ok(w);
        }
        let w = RobustWindow::new(
            &self.eigenspace,
            plane,
            channels,
            robust.stride,
            robust.max_window,
        )?;
        Ok(self.window.0.get_or_init(|| w))
    }
}

/// Aligns the centred rotation vector of `planes` to its robust
/// reconstruction in the stage's eigenspace, starting at the part position
/// `start` (full-resolution pixels): IRLS projection and a Gauss–Newton
/// shift step, alternated, on the window of the eigenspace's support.
/// Returns the eigenspace coordinates and the refined position.
fn align(
    stage: &Stage,
    preprocess: &Preprocess,
    planes: &Planes,
    start: (f64, f64),
    robust: &Robust,
) -> Result<(Vec<f64>, (f64, f64))> {
    let f = preprocess.downsample as f64;
    let win = stage.robust_window(planes.size(), planes.planes.len(), robust)?;
    let f = f * win.window.step as f64;
    let mut c = start;
    let mut weights: Option<Vec<f32>> = None;
    let mut converged = false;
    let mut it = 0;
    loop {
        let r = preprocess.rotation_window_vector(planes, c, &win.window);
        let fit =
            win.restricted
                .fit_robust(&r, weights.as_deref(), robust.iterations, robust.epsilon)?;
        if !(fit.scale.is_finite() && fit.scale > 0.0) || fit.coords.iter().any(|v| !v.is_finite())
        {
            // Nothing like the part in view: the plain projection at the start.
            let v = preprocess.rotation_vector(planes, start);
            return Ok((stage.eigenspace.project(&v)?, start));
        }
        if converged || it >= robust.align_iterations {
            // The coordinates: least squares on the pixels the aligned fit
            // explains (|residual| ≤ trim·level, tapering to 0 at twice
            // that) — the plain projection's efficiency where nothing is
            // occluded, without the pixels that are.
            let level = fit.epsilon as f64 / robust.epsilon;
            let tau = (robust.trim * level) as f32;
            let inliers: Vec<f32> = fit
                .residual
                .iter()
                .map(|r| (2.0 - r.abs() / tau).clamp(0.0, 1.0))
                .collect();
            let trimmed = win
                .restricted
                .fit_robust(&r, Some(&inliers), 1, robust.epsilon)?;
            if trimmed.scale.is_finite()
                && trimmed.scale > 0.0
                && trimmed.coords.iter().all(|v| v.is_finite())
            {
                return Ok((trimmed.coords, c));
            }
            return Ok((fit.coords, c));
        }
        it += 1;
        let Some((dx, dy)) = align_step(
            &r,
            &fit.residual,
            &fit.weights,
            win.window.width,
            win.window.height,
        ) else {
            return Ok((fit.coords, c));
        };
        c = (c.0 + dx * f, c.1 + dy * f);
        converged = dx.hypot(dy) < 0.01;
        weights = Some(fit.weights);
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
        planes: &[Planes],
        offsets: &[Offset],
        subset: &[usize],
    ) -> Result<Level> {
        let s = params.symmetry_deg;
        let pre = &params.preprocess;
        let k_space = space_components(params, subset.len());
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
        let r_vecs: Vec<Vec<f32>> = subset
            .par_iter()
            .map(|&i| pre.rotation_vector(&planes[i], planes[i].part_px))
            .collect();
        check_finite(&r_vecs)?;
        // The part positions the controllers see: located, or (robust)
        // refined by the same alignment as at prediction.
        let mut positions: Vec<(f64, f64)> = subset.iter().map(|&i| planes[i].part_px).collect();
        let rotation = match &params.robust {
            None => Stage::fit(params, &r_vecs, k_space, |e, v| e.project(v), &[la, lb])?,
            Some(robust) => {
                let mut stage = Stage {
                    eigenspace: Eigenspace::params(k_space).fit(&r_vecs)?,
                    controllers: Vec::new(),
                    window: Lazy::default(),
                };
                drop(r_vecs);
                let fits: Vec<(Vec<f64>, (f64, f64))> = subset
                    .par_iter()
                    .map(|&i| align(&stage, pre, &planes[i], planes[i].part_px, robust))
                    .collect::<Result<_>>()?;
                let inputs: Vec<Vec<f64>> = fits
                    .iter()
                    .map(|(c, _)| c[..params.components].to_vec())
                    .collect();
                positions = fits.iter().map(|(_, p)| *p).collect();
                stage.controllers = [la, lb]
                    .iter()
                    .map(|t| params.controller.train(&inputs, t))
                    .collect::<Result<Vec<_>>>()?;
                stage
            }
        };
        let translation = match source {
            TranslationSource::Eigenspace => {
                let t_vecs: Vec<Vec<f32>> = subset
                    .par_iter()
                    .zip(&positions)
                    .map(|(&i, &p)| pre.translation_vector(&planes[i], p))
                    .collect();
                check_finite(&t_vecs)?;
                let targets = [ux, uy];
                let stage = match &params.robust {
                    None => Stage::fit(params, &t_vecs, k_space, |e, v| e.project(v), &targets)?,
                    Some(r) => Stage::fit(
                        params,
                        &t_vecs,
                        k_space,
                        |e, v| Ok(e.project_robust(v, None, r.iterations, r.epsilon)?.coords),
                        &targets,
                    )?,
                };
                Translation::Eigenspace(stage)
            }
            TranslationSource::Position => {
                let inputs: Vec<Vec<f64>> = positions.iter().map(|p| vec![p.0, p.1]).collect();
                Translation::Position(vec![
                    params.controller.train(&inputs, &ux)?,
                    params.controller.train(&inputs, &uy)?,
                ])
            }
        };
        Ok(Level {
            translation,
            rotation,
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

    /// The estimate with occlusion-robust projections; the part position
    /// starts at `start` (full-resolution pixels) and is refined by aligning
    /// the centred rotation vector to its robust reconstruction. Returns
    /// the estimate and the refined position.
    fn estimate_robust(
        &self,
        preprocess: &Preprocess,
        planes: &Planes,
        start: (f64, f64),
        robust: &Robust,
        symmetry_deg: f64,
    ) -> Result<(Offset, (f64, f64))> {
        let (coords, c) = align(&self.rotation, preprocess, planes, start, robust)?;
        let u = match &self.translation {
            Translation::Eigenspace(stage) => {
                let t = preprocess.translation_vector(planes, c);
                let coords = stage
                    .eigenspace
                    .project_robust(&t, None, robust.iterations, robust.epsilon)?
                    .coords;
                stage.outputs(&coords)
            }
            Translation::Position(k) => k.iter().map(|k| k.eval(&[c.0, c.1])).collect(),
        };
        let l = self.rotation.outputs(&coords);
        let angle = decode_angle(AngleCode { la: l[0], lb: l[1] }, symmetry_deg);
        let (sn, cs) = angle.to_radians().sin_cos();
        let o = Offset::new(cs * u[0] - sn * u[1], sn * u[0] + cs * u[1], angle);
        if !o.is_finite() {
            return Err(PositioningError::NonFinite("offset estimate".into()));
        }
        Ok((o, c))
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
                if c.inputs() > stage.eigenspace.components()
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

/// One Gauss–Newton step of the weighted (IRLS) alignment of the vector
/// `r` to its reconstruction `t = r − residual`: the shift `δ` (plane
/// pixels) of the sampling position that minimises
/// `Σ w (r − t + ∇t·δ)²`, with `∇t` by central differences in each
/// channel's `w × h` block. `None` if the system is singular (no
/// structure to align). Steps are limited to 2 px.
fn align_step(
    r: &[f32],
    residual: &[f32],
    weights: &[f32],
    w: usize,
    h: usize,
) -> Option<(f64, f64)> {
    let block = w * h;
    if block == 0
        || r.len() % block != 0
        || residual.len() != r.len()
        || weights.len() != r.len()
        || w < 3
        || h < 3
    {
        return None;
    }
    #[cfg(target_arch = "x86_64")]
    {
        if is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2, checked just above.
            return unsafe { align_step_avx2(r, residual, weights, w, h) };
        }
    }
    align_step_impl(r, residual, weights, w, h)
}

/// [`align_step_impl`] with the chunk loop in AVX2 intrinsics (the
/// compiler does not vectorise the six-way zip): the same operations lane
/// by lane, without FMA, so the same sums.
///
/// # Safety
/// The CPU must support AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn align_step_avx2(
    r: &[f32],
    residual: &[f32],
    weights: &[f32],
    w: usize,
    h: usize,
) -> Option<(f64, f64)> {
    use std::arch::x86_64::*;
    let chunks = |left: &[f32],
                  right: &[f32],
                  up: &[f32],
                  down: &[f32],
                  wt: &[f32],
                  res: &[f32],
                  acc: &mut [[f32; 8]; 5]| {
        let full = left.len() / 8 * 8;
        debug_assert!([right, up, down, wt, res].iter().all(|s| s.len() >= full));
        let half = _mm256_set1_ps(0.5);
        let mut v = [_mm256_setzero_ps(); 5];
        let mut i = 0;
        while i < full {
            // SAFETY: i + 8 <= full <= the length of every slice.
            let ld = |s: &[f32]| _mm256_loadu_ps(s.as_ptr().add(i));
            let gx = _mm256_mul_ps(half, _mm256_sub_ps(ld(right), ld(left)));
            let gy = _mm256_mul_ps(half, _mm256_sub_ps(ld(down), ld(up)));
            let wc = ld(wt);
            let (wx, wy) = (_mm256_mul_ps(wc, gx), _mm256_mul_ps(wc, gy));
            let e = ld(res);
            v[0] = _mm256_add_ps(v[0], _mm256_mul_ps(wx, gx));
            v[1] = _mm256_add_ps(v[1], _mm256_mul_ps(wx, gy));
            v[2] = _mm256_add_ps(v[2], _mm256_mul_ps(wy, gy));
            v[3] = _mm256_add_ps(v[3], _mm256_mul_ps(wx, e));
            v[4] = _mm256_add_ps(v[4], _mm256_mul_ps(wy, e));
            i += 8;
        }
        for (a, v) in acc.iter_mut().zip(v) {
            _mm256_storeu_ps(a.as_mut_ptr(), v);
        }
        full
    };
    align_step_rows(r, residual, weights, w, h, chunks)
}

/// [`align_step`] after its checks (`r`, `residual`, `weights` of one
/// length, a multiple of `w·h`, `w, h ≥ 3`), portable.
// Lane-indexed loops: the lane order is the point.
#[allow(clippy::needless_range_loop)]
fn align_step_impl(
    r: &[f32],
    residual: &[f32],
    weights: &[f32],
    w: usize,
    h: usize,
) -> Option<(f64, f64)> {
    let chunks = |left: &[f32],
                  right: &[f32],
                  up: &[f32],
                  down: &[f32],
                  wt: &[f32],
                  res: &[f32],
                  acc: &mut [[f32; 8]; 5]| {
        let full = left.len() / 8 * 8;
        for i in (0..full).step_by(8) {
            for l in 0..8 {
                let k = i + l;
                let gx = 0.5 * (right[k] - left[k]);
                let gy = 0.5 * (down[k] - up[k]);
                let (wx, wy) = (wt[k] * gx, wt[k] * gy);
                acc[0][l] += wx * gx;
                acc[1][l] += wx * gy;
                acc[2][l] += wy * gy;
                acc[3][l] += wx * res[k];
                acc[4][l] += wy * res[k];
            }
        }
        full
    };
    align_step_rows(r, residual, weights, w, h, chunks)
}

/// The sums of [`align_step`] row by row: per interior row, five sums in
/// eight f32 lanes (lane l takes the pixels l, l + 8, … — `chunks` adds the
/// row's whole chunks of eight and returns how many pixels it took; the
/// tail goes to lane 0), flushed to f64 per row; then the step.
#[inline(always)]
fn align_step_rows(
    r: &[f32],
    residual: &[f32],
    weights: &[f32],
    w: usize,
    h: usize,
    chunks: impl Fn(&[f32], &[f32], &[f32], &[f32], &[f32], &[f32], &mut [[f32; 8]; 5]) -> usize,
) -> Option<(f64, f64)> {
    let block = w * h;
    let (mut hxx, mut hxy, mut hyy, mut gx_e, mut gy_e) = (0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64);
    // The reconstruction.
    let t: Vec<f32> = r.iter().zip(residual).map(|(a, b)| a - b).collect();
    for b in 0..r.len() / block {
        let o = b * block;
        for y in 1..h - 1 {
            let row = o + y * w;
            let n = w - 2;
            let left = &t[row..row + n];
            let right = &t[row + 2..row + 2 + n];
            let up = &t[row - w + 1..row - w + 1 + n];
            let down = &t[row + w + 1..row + w + 1 + n];
            let wt = &weights[row + 1..row + 1 + n];
            let res = &residual[row + 1..row + 1 + n];
            let mut acc = [[0.0f32; 8]; 5];
            let full = chunks(left, right, up, down, wt, res, &mut acc);
            for i in full..n {
                let gx = 0.5 * (right[i] - left[i]);
                let gy = 0.5 * (down[i] - up[i]);
                let (wx, wy) = (wt[i] * gx, wt[i] * gy);
                acc[0][0] += wx * gx;
                acc[1][0] += wx * gy;
                acc[2][0] += wy * gy;
                acc[3][0] += wx * res[i];
                acc[4][0] += wy * res[i];
            }
            let sum = |k: usize| acc[k].iter().map(|&v| v as f64).sum::<f64>();
            hxx += sum(0);
            hxy += sum(1);
            hyy += sum(2);
            gx_e += sum(3);
            gy_e += sum(4);
        }
    }
    let det = hxx * hyy - hxy * hxy;
    if !(det.is_finite() && det > 1e-12 * (hxx * hyy).max(1e-300)) {
        return None;
    }
    // δ = −H⁻¹ g
    let dx = -(hyy * gx_e - hxy * gy_e) / det;
    let dy = -(-hxy * gx_e + hxx * gy_e) / det;
    let n = dx.hypot(dy);
    let k = if n > 2.0 { 2.0 / n } else { 1.0 };
    (dx.is_finite() && dy.is_finite()).then_some((dx * k, dy * k))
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
    #[serde(default)]
    robust: Option<Robust>,
    /// The sub-step angle refinement of the final estimate, if trained.
    #[serde(default)]
    refine: Option<AngleRefinement>,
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
            robust: None,
            fine_translation: TranslationSource::Eigenspace,
            refine: None,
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
            .fine_translation(TranslationSource::Position)
            .robust(Some(Robust::default()))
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
        if let Some(robust) = &self.robust {
            return self.predict_robust(image, part_px, robust);
        }
        let planes = self.preprocess.planes(image, part_px)?;
        let v = ImageVectors {
            translation: self.preprocess.translation_vector(&planes, planes.part_px),
            rotation: self.preprocess.rotation_vector(&planes, planes.part_px),
            part_px: planes.part_px,
        };
        if v.translation
            .iter()
            .chain(&v.rotation)
            .any(|x| !x.is_finite())
        {
            return Err(PositioningError::NonFinite("image vector".into()));
        }
        let coarse = self.coarse.estimate(&v, self.symmetry_deg)?;
        if let Some((region, fine)) = &self.fine {
            if region.contains(&coarse) {
                let o = fine.estimate(&v, self.symmetry_deg)?;
                return self.refined(image, &planes, planes.part_px, o);
            }
            return Ok(coarse);
        }
        self.refined(image, &planes, planes.part_px, coarse)
    }

    /// Whether predictions are occlusion-robust, and how.
    pub fn robust_prediction(&self) -> Option<&Robust> {
        self.robust.as_ref()
    }

    /// Switches occlusion-robust prediction on (with these parameters) or
    /// off; it changes only how images are projected at prediction.
    pub fn with_robust(mut self, robust: Option<Robust>) -> Result<Self> {
        if let Some(r) = &robust {
            r.validate()?;
        }
        self.robust = robust;
        // Fresh caches (a clone does not keep them).
        self.coarse = self.coarse.clone();
        self.fine = self.fine.clone();
        Ok(self)
    }

    fn predict_robust(
        &self,
        image: &RgbImage,
        part_px: Option<(f64, f64)>,
        robust: &Robust,
    ) -> Result<Offset> {
        let planes = self.preprocess.planes(image, part_px)?;
        let (coarse, at) = self.coarse.estimate_robust(
            &self.preprocess,
            &planes,
            planes.part_px,
            robust,
            self.symmetry_deg,
        )?;
        if let Some((region, fine)) = &self.fine {
            if region.contains(&coarse) {
                let (o, at) = fine.estimate_robust(
                    &self.preprocess,
                    &planes,
                    at,
                    &robust.fine(),
                    self.symmetry_deg,
                )?;
                return self.refined(image, &planes, at, o);
            }
            return Ok(coarse);
        }
        self.refined(image, &planes, at, coarse)
    }

    /// `o` with its angle refined (if the model has a refinement and it
    /// applies), the gripper-frame translation kept; the part at `at`
    /// (full-resolution pixels).
    fn refined(
        &self,
        image: &RgbImage,
        planes: &Planes,
        at: (f64, f64),
        o: Offset,
    ) -> Result<Offset> {
        let Some(r) = &self.refine else {
            return Ok(o);
        };
        if o.angle_deg.is_nan() || o.angle_deg.abs() > r.params.fit_range_deg {
            return Ok(o);
        }
        let own = refine_preprocess(&self.preprocess, &r.params);
        let local = match &own {
            Some(p) => Some(r.local_planes(p, image, at)?),
            None => None,
        };
        let (planes, part) = match &local {
            Some((p, part)) => (p, *part),
            None => (planes, self.preprocess.to_plane_px(at)),
        };
        let Some(angle) = r.refine(planes, part, o.angle_deg) else {
            return Ok(o);
        };
        // u = R(−α̂)·(x, y), the gripper-frame translation, turned by the refined angle.
        let (s, c) = (-o.angle_deg).to_radians().sin_cos();
        let u = (c * o.x_mm - s * o.y_mm, s * o.x_mm + c * o.y_mm);
        let (s, c) = angle.to_radians().sin_cos();
        Ok(Offset::new(c * u.0 - s * u.1, s * u.0 + c * u.1, angle))
    }

    /// The angle refinement, if trained.
    pub fn angle_refinement(&self) -> Option<&AngleRefinement> {
        self.refine.as_ref()
    }

    /// The model with this angle refinement (`None`: without one), e.g. to
    /// compare predictions with and without it.
    pub fn with_angle_refinement(mut self, refine: Option<AngleRefinement>) -> Self {
        self.refine = refine;
        self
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
        if let Some(r) = &self.robust {
            r.validate()?;
        }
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
        if let Some(r) = &self.refine {
            r.validate()?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn align_step_is_the_same_with_and_without_avx2() {
        let mut state = 7u32;
        let mut next = || {
            state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
            (state >> 8) as f32 / (1u32 << 24) as f32
        };
        // Widths with and without a tail of fewer than eight, two blocks.
        for (w, h, blocks) in [(3, 3, 1), (21, 9, 2), (70, 70, 1)] {
            let len = w * h * blocks;
            let r: Vec<f32> = (0..len).map(|_| next()).collect();
            let residual: Vec<f32> = (0..len).map(|_| next() - 0.5).collect();
            let weights: Vec<f32> = (0..len).map(|_| 0.5 + next()).collect();
            let a = align_step(&r, &residual, &weights, w, h);
            let b = align_step_impl(&r, &residual, &weights, w, h);
            let bits = |s: Option<(f64, f64)>| s.map(|(x, y)| (x.to_bits(), y.to_bits()));
            assert!(a.is_some(), "{w}×{h}");
            assert_eq!(bits(a), bits(b), "{w}×{h}×{blocks}");
        }
        assert!(align_step(&[0.0; 8], &[0.0; 8], &[1.0; 8], 3, 3).is_none());
    }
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

    /// `view` in colour: a yellow part on a grey table (what the
    /// saturation foreground expects).
    fn coloured(o: &Offset) -> RgbImage {
        let mut img = view(o);
        for p in img.pixels_mut() {
            let t = (p.0[0] as f32 - 80.0) / 150.0; // part coverage 0..1
            let mix = |a: f32, b: f32| (a + (b - a) * t).round() as u8;
            *p = Rgb([mix(90.0, 230.0), mix(90.0, 200.0), mix(90.0, 30.0)]);
        }
        img
    }

    /// `coloured` with a grey bar (an unsaturated occluder) over the pixels
    /// with `k < x + y < k + 12`, across the part's lower-right corner.
    fn occluded(o: &Offset, k: u32) -> RgbImage {
        let mut img = coloured(o);
        for (x, y, p) in img.enumerate_pixels_mut() {
            if x + y > k && x + y < k + 12 {
                *p = Rgb([120, 118, 115]);
            }
        }
        img
    }

    #[test]
    fn robust_prediction_is_not_pulled_by_an_occluder() {
        let mut samples = Vec::new();
        for i in -4..=4 {
            for j in -4..=4 {
                let o = Offset::new(i as f64, j as f64, 0.0);
                samples.push(TrainingSample {
                    image: coloured(&o),
                    offset: o,
                    part_px: None,
                });
            }
        }
        for a in (-84..=84).step_by(6) {
            let o = Offset::new(0.0, 0.0, a as f64);
            samples.push(TrainingSample {
                image: coloured(&o),
                offset: o,
                part_px: None,
            });
        }
        let params = PositioningModel::recommended(180.0);
        assert!(params.robust.is_some());
        // A small image: every pixel (no stride).
        let params = params.robust(Some(Robust {
            stride: 1,
            max_window: 0,
            ..Robust::default()
        }));
        let robust = params.fit(&samples).unwrap();
        let plain = params.clone().robust(None).fit(&samples).unwrap();
        let truth = Offset::new(0.5, -0.5, 0.0);
        // Unoccluded: both are right.
        for m in [&robust, &plain] {
            let e = m.predict(&coloured(&truth)).unwrap();
            assert!(
                (e.x_mm - truth.x_mm).abs() < 0.25 && (e.y_mm - truth.y_mm).abs() < 0.25,
                "{e:?}"
            );
        }
        // The bar hides a corner of the part (centre ≈ (32, 26), corner at
        // x + y ≈ 75; most of the outline stays visible): the centroid moves
        // away from it, the aligned position does not.
        let img = occluded(&truth, 68);
        let (p, r) = (plain.predict(&img).unwrap(), robust.predict(&img).unwrap());
        let err = |e: Offset| (e.x_mm - truth.x_mm).hypot(e.y_mm - truth.y_mm);
        assert!(
            err(p) > 0.3,
            "the occluder should bias the plain estimate: {p:?}"
        );
        assert!(err(r) < 0.5 * err(p), "robust {r:?} vs plain {p:?}");
        assert!(err(r) < 0.2, "{r:?}");
        // The switch survives a JSON round trip and can be turned off.
        let back = PositioningModel::from_json(&robust.to_json()).unwrap();
        assert_eq!(back.robust_prediction(), robust.robust_prediction());
        let off = back.with_robust(None).unwrap();
        assert!(off.robust_prediction().is_none());
    }

    #[test]
    fn fine_only_samples_train_the_fine_level_only() {
        let sample = |o: Offset| TrainingSample {
            image: view(&o),
            offset: o,
            part_px: None,
        };
        let mut samples = Vec::new();
        for i in -2..=2 {
            for j in -2..=2 {
                for a in [-6.0, 0.0, 6.0] {
                    samples.push(sample(Offset::new(i as f64, j as f64, a)));
                }
            }
        }
        let n = samples.len();
        for a in [-3.0, 3.0] {
            for i in -1..=1 {
                samples.push(sample(Offset::new(i as f64, 0.0, a)));
            }
        }
        let marks: Vec<bool> = (0..samples.len()).map(|i| i >= n).collect();
        let p = PositioningModel::params(180.0).fine(Some(FineStage {
            range_mm: 3.0,
            angle_range_deg: 6.0,
            components: None,
        }));
        let base = p.fit(&samples[..n]).unwrap();
        let split = p.fit_with_fine_only(&samples, &marks).unwrap();
        let all = p.fit(&samples).unwrap();
        let json = |l: &Level| serde_json::to_string(l).unwrap();
        assert_eq!(json(base.coarse()), json(split.coarse()));
        assert_ne!(json(base.coarse()), json(all.coarse()));
        assert_eq!(json(&split.fine().unwrap().1), json(&all.fine().unwrap().1));
        assert!(matches!(
            p.fit_with_fine_only(&samples, &marks[1..]),
            Err(PositioningError::InvalidParameter(_))
        ));
        assert!(matches!(
            p.fit_with_fine_only(&samples, &vec![true; samples.len()]),
            Err(PositioningError::TooFewSamples { .. })
        ));
    }

    /// `view` through the camera's defocus: a 3 × 3 box blur.
    fn blurred(o: &Offset) -> RgbImage {
        let img = view(o);
        let (w, h) = img.dimensions();
        RgbImage::from_fn(w, h, |x, y| {
            let mut acc = [0u32; 3];
            for dy in -1i64..=1 {
                for dx in -1i64..=1 {
                    let xx = (x as i64 + dx).clamp(0, w as i64 - 1) as u32;
                    let yy = (y as i64 + dy).clamp(0, h as i64 - 1) as u32;
                    for (a, v) in acc.iter_mut().zip(img.get_pixel(xx, yy).0) {
                        *a += v as u32;
                    }
                }
            }
            Rgb(acc.map(|a| ((a + 4) / 9) as u8))
        })
    }

    #[test]
    fn angle_refinement_sharpens_the_final_angle_and_round_trips() {
        let view = blurred;
        let sample = |o: Offset| TrainingSample {
            image: view(&o),
            offset: o,
            part_px: None,
        };
        let mut samples = Vec::new();
        for i in -2..=2 {
            for j in -2..=2 {
                for a in -3..=3 {
                    samples.push(sample(Offset::new(i as f64, j as f64, a as f64)));
                }
            }
        }
        for a in (-84..=84).step_by(12) {
            samples.push(sample(Offset::new(0.0, 0.0, a as f64)));
        }
        let p = PositioningModel::params(180.0).fine(Some(FineStage {
            range_mm: 2.0,
            angle_range_deg: 3.0,
            components: None,
        }));
        let plain = p.fit(&samples).unwrap();
        assert!(plain.angle_refinement().is_none());
        let refined = p
            .clone()
            .refine(Some(RefineParams::default()))
            .fit(&samples)
            .unwrap();
        let (rms, n) = refined.angle_refinement().unwrap().fit_rms_deg();
        assert!(n >= 100 && rms < 0.1, "gain fit: {rms}° on {n} images");
        // Between the training angles and positions.
        let (mut worst, mut worst_plain): (f64, f64) = (0.0, 0.0);
        for truth in [
            Offset::new(0.3, -0.4, 0.6),
            Offset::new(-0.7, 0.2, -1.4),
            Offset::new(0.1, 0.5, 2.3),
        ] {
            let e = refined.predict(&view(&truth)).unwrap();
            worst = worst.max((e.angle_deg - truth.angle_deg).abs());
            let u = plain.predict(&view(&truth)).unwrap();
            worst_plain = worst_plain.max((u.angle_deg - truth.angle_deg).abs());
            assert!((e.x_mm - u.x_mm).abs() < 0.05 && (e.y_mm - u.y_mm).abs() < 0.05);
        }
        // A small part (24 × 12 px): the controllers are off by up to ~0.6°.
        assert!(
            worst < 0.15 && worst < 0.5 * worst_plain,
            "refined angle off by {worst}°, unrefined {worst_plain}°"
        );
        // Far from the optimum (coarse level only): unchanged.
        let far = view(&Offset::new(0.0, 0.0, 40.0));
        assert_eq!(refined.predict(&far).unwrap(), plain.predict(&far).unwrap());
        // The refinement survives a JSON round trip; a corrupt one is an error.
        let back = PositioningModel::from_json(&refined.to_json()).unwrap();
        assert_eq!(back.angle_refinement(), refined.angle_refinement());
        let json = refined
            .to_json()
            .replace("\"gain\":", "\"gain\":0.0,\"x\":");
        assert!(PositioningModel::from_json(&json).is_err());
        // Without training images at α = 0 the refinement cannot be trained.
        let no_zero: Vec<TrainingSample> = samples
            .iter()
            .filter(|s| s.offset.angle_deg != 0.0)
            .cloned()
            .collect();
        assert!(matches!(
            p.refine(Some(RefineParams::default())).fit(&no_zero),
            Err(PositioningError::Degenerate(_))
        ));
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
