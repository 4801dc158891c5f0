//! Image tests that reject a candidate: face material, holes and faces
//! beyond an end, unexplained side ends, shorter parts, neighbours and
//! duplicates.

use image::RgbImage;

use super::evidence::{
    fast_atan2, orientation_bin, projector, ImageEvidence, OrientationMap, END_CONTOUR_UNSUPPORTED,
};
use super::prepare::{
    in_box, inside_polygon, outline_box, segment_distance, segment_distance_squared, EndCheck,
    Prepared, HOLE_RING, HOLE_WINDOW, SAMPLE_STEP,
};
use crate::geometry::Homography;
use crate::recognition::colour;
use crate::recognition::configurations::dist;

/// An end contour counts as seen at a shifted place when at least this
/// fraction of its samples is supported there…
const SHIFTED_END_SUPPORTED: f64 = 0.6;
/// The rest of a part beyond a shorter part's end is explained as occluded
/// when more than this fraction of it lies under parts found whole.
const OCCLUDED_FACE: f64 = 0.25;
/// …when their outlines overlap by less than this (intersection over union).
const NEIGHBOUR_OVERLAP: f64 = 0.4;
/// The face's material seen on at least this fraction of the face beyond a
/// shorter part's end shows the part running on (see [`shorter_end_inside`]).
const FACE_RUNS_ON: f64 = 0.3;
/// Farthest inward shift of an end contour, fraction of the line's length.
const MAX_END_SHIFT: f64 = 0.7;

/// Two colours are of one material: both chromatic with hues within
/// [`SAME_HUE_DEG`] — and, when `lit` (the same light too), intensities
/// within [`SAME_INTENSITY`] — or both achromatic with intensities within
/// [`SAME_INTENSITY`]. A shadow falling across a coloured face keeps its
/// hue; what shows through a hole is another material or far darker.
fn same_material(face: &colour::ColourSample, hsv: (f64, f64, f64), lit: bool) -> bool {
    let (h, s, v) = hsv;
    let bright = (255.0 * v - face.intensity).abs() <= SAME_INTENSITY;
    if face.saturation >= colour::SATURATED {
        s >= 0.5 * face.saturation
            && colour::angle_diff_deg(h, face.hue_deg) <= SAME_HUE_DEG
            && (bright || !lit)
    } else {
        s < colour::SATURATED && bright
    }
}

/// Whether image point `q` lies inside `image` by a pixel's margin (where
/// its colour can be read with the pixel's neighbours).
pub(super) fn in_image(image: &RgbImage, q: [f64; 2]) -> bool {
    q[0] >= 1.0
        && q[1] >= 1.0
        && q[0] <= image.width() as f64 - 2.0
        && q[1] <= image.height() as f64 - 2.0
}

/// How many of the image points `pts` (in view) show `face`'s material, in
/// any light ([`same_material`] with `lit` false).
pub(super) fn count_same_material(
    image: &RgbImage,
    face: &colour::ColourSample,
    pts: &[[f64; 2]],
) -> usize {
    pts.iter()
        .filter(|q| {
            let px = image.get_pixel(q[0].round() as u32, q[1].round() as u32).0;
            same_material(face, colour::rgb_to_hsv(px), false)
        })
        .count()
}

/// Whether end `e` has an end contour (three samples at least) of which
/// less than [`END_CONTOUR_UNSUPPORTED`] is supported (`sample_hit`): the
/// end is not seen where the model puts it.
fn end_unseen(e: &EndCheck, sample_hit: &[bool]) -> bool {
    let seen = e.end.iter().filter(|&&k| sample_hit[k]).count();
    e.end.len() >= 3 && (seen as f64) < END_CONTOUR_UNSUPPORTED * e.end.len() as f64
}

/// Hue difference within which two chromatic colours are one material, degrees.
const SAME_HUE_DEG: f64 = 12.0;
/// Intensity difference (0–255) within which two achromatic colours are one material.
const SAME_INTENSITY: f64 = 20.0;

/// Whether the image shows the part's next hole beyond one of its ends whose
/// contour is unseen — as the material does, not as a fitted conic (which
/// [`hole_beyond_end`] looks for; texture or a weak wall often breaks the
/// hole's contour up): at the next hole's place ([`EndCheck::next_hole`],
/// not `hidden`), a ring around it shows the face's own material (the
/// interior probes' majority colour) while the hole's middle does not —
/// what lies under the part shows through. A part continuing there has a
/// hole there; a real end under an occluder shows the occluder's surface,
/// not a hole in the part's material.
pub(super) fn next_hole_seen(
    h: &Homography,
    prep: &Prepared,
    image: &RgbImage,
    sample_hit: &[bool],
    hidden: &dyn Fn([f64; 2]) -> bool,
) -> bool {
    let proj = projector(h.matrix());
    let in_view = |q: [f64; 2]| in_image(image, q);
    let material = |q: [f64; 2]| {
        let px = image.get_pixel(q[0].round() as u32, q[1].round() as u32).0;
        colour::rgb_to_hsv(px)
    };
    let mut fc: Option<Option<colour::ColourSample>> = None;
    prep.ends.iter().any(|e| {
        let Some((c, r)) = e.next_hole else {
            return false;
        };
        if !end_unseen(e, sample_hit) {
            return false;
        }
        // the face's material, measured once (lazily: most ends are seen)
        let face = *fc.get_or_insert_with(|| face_material(h, prep, image, hidden));
        let Some(face) = face else {
            return false;
        };
        // `r` is the hole's size (geometric mean of its semi-axes)
        let ring_at = |k: usize, f: f64| {
            let a = k as f64 * std::f64::consts::TAU / 8.0;
            [c[0] + f * r * a.cos(), c[1] + f * r * a.sin()]
        };
        let (mut ring, mut ring_same) = (0usize, 0usize);
        for k in 0..8 {
            let Some(q) = proj(ring_at(k, HOLE_RING)) else {
                continue;
            };
            if !in_view(q) || hidden(q) {
                continue;
            }
            ring += 1;
            ring_same += usize::from(same_material(&face, material(q), false));
        }
        let (mut mid, mut mid_other) = (0usize, 0usize);
        for k in 0..5 {
            let p = if k == 0 {
                c
            } else {
                ring_at(2 * (k - 1), HOLE_MIDDLE)
            };
            let Some(q) = proj(p) else { continue };
            if !in_view(q) || hidden(q) {
                continue;
            }
            mid += 1;
            mid_other += usize::from(!same_material(&face, material(q), true));
        }
        ring >= 5
            && ring_same as f64 >= HOLE_RING_SAME * ring as f64
            && mid >= 3
            && mid_other as f64 >= HOLE_RING_SAME * mid as f64
    })
}

/// The majority colour of the part's face under `h`: its interior probes in
/// view and not `hidden` (at least [`MIN_FACE_PROBES`] of them).
fn face_material(
    h: &Homography,
    prep: &Prepared,
    image: &RgbImage,
    hidden: &dyn Fn([f64; 2]) -> bool,
) -> Option<colour::ColourSample> {
    let proj = projector(h.matrix());
    let pts: Vec<[f64; 2]> = prep
        .interior
        .iter()
        .filter_map(|&p| proj(p))
        .filter(|&q| in_image(image, q) && !hidden(q))
        .collect();
    (pts.len() >= MIN_FACE_PROBES)
        .then(|| colour::measure(image, &pts))
        .flatten()
}

/// [`face_material`] (nothing hidden) from at most [`SPARSE_FACE_PROBES`]
/// of the interior probes, spread over the face: one part's face is of one
/// material, and fewer probes cost less.
fn sparse_face_material(
    h: &Homography,
    prep: &Prepared,
    image: &RgbImage,
) -> Option<colour::ColourSample> {
    let proj = projector(h.matrix());
    let step = prep.interior.len().div_ceil(SPARSE_FACE_PROBES).max(1);
    let pts: Vec<[f64; 2]> = prep
        .interior
        .iter()
        .step_by(step)
        .filter_map(|&p| proj(p))
        .filter(|&q| in_image(image, q))
        .collect();
    (pts.len() >= MIN_SPLIT_PROBES)
        .then(|| colour::measure(image, &pts))
        .flatten()
}

/// See [`sparse_face_material`].
const SPARSE_FACE_PROBES: usize = 48;

/// Where the face's own material runs on just beyond one of the part's
/// ends whose contour is unseen: the probes there in view and not `hidden`
/// ([`EndCheck::beyond`], image frame), when there are at least
/// [`BEYOND_SEEN`] of them and [`HOLE_RING_SAME`] of them show the face's
/// material. The part continues there — a shorter part taken at
/// the seen end of a longer one whose rest is hidden, or one placed a hole
/// off. An end under an occluder shows the occluder beyond it.
pub(super) fn face_beyond_end(
    h: &Homography,
    prep: &Prepared,
    image: &RgbImage,
    sample_hit: &[bool],
    hidden: &dyn Fn([f64; 2]) -> bool,
) -> Option<Vec<[f64; 2]>> {
    let proj = projector(h.matrix());
    let mut fc: Option<Option<colour::ColourSample>> = None;
    prep.ends.iter().find_map(|e| {
        if e.beyond.is_empty() || !end_unseen(e, sample_hit) {
            return None;
        }
        let pts: Vec<[f64; 2]> = e
            .beyond
            .iter()
            .filter_map(|&p| proj(p))
            .filter(|&q| in_image(image, q) && !hidden(q))
            .collect();
        if pts.len() < BEYOND_SEEN {
            return None;
        }
        // the face's material, measured once (lazily: most ends are seen)
        let face = (*fc.get_or_insert_with(|| face_material(h, prep, image, hidden)))?;
        let same = count_same_material(image, &face, &pts);
        (same as f64 >= HOLE_RING_SAME * pts.len() as f64).then_some(pts)
    })
}

/// Probes beyond an end in view needed for [`face_beyond_end`].
const BEYOND_SEEN: usize = 4;

/// Whether the face of `prep` under `h` is another part's inside `poly`
/// (that part's outline) and not outside it: its interior probes inside
/// `poly` and those outside (at least [`MIN_SPLIT_PROBES`] of each, in view)
/// — at most [`SPLIT_SAME`] of those outside show the material inside
/// (measured on a sparse sample of those inside). A candidate whose face
/// is a part seen whole where it covers it, and of other stuff elsewhere,
/// lies under that part if anywhere: its contour there is the other part's.
pub(super) fn face_is_other_part_inside(
    h: &Homography,
    prep: &Prepared,
    image: &RgbImage,
    poly: &[[f64; 2]],
) -> bool {
    let proj = projector(h.matrix());
    let (mut inside, mut outside) = (Vec::new(), Vec::new());
    for q in prep
        .interior
        .iter()
        .filter_map(|&p| proj(p))
        .filter(|&q| in_image(image, q))
    {
        if inside_polygon(poly, q) {
            inside.push(q);
        } else {
            outside.push(q);
        }
    }
    if inside.len() < MIN_SPLIT_PROBES || outside.len() < MIN_SPLIT_PROBES {
        return false;
    }
    let step = inside.len().div_ceil(SPARSE_FACE_PROBES).max(1);
    let sample: Vec<[f64; 2]> = inside.iter().step_by(step).copied().collect();
    let Some(other) = colour::measure(image, &sample) else {
        return false;
    };
    count_same_material(image, &other, &inside) as f64 >= HOLE_RING_SAME * inside.len() as f64
        && count_same_material(image, &other, &outside) as f64 <= SPLIT_SAME * outside.len() as f64
}

/// Probes outside a side's extension, in end widths from it
/// ([`other_face_beyond_ends`]).
const OUTSIDE_SIDE: f64 = 0.2;

/// Probes needed on either side for [`face_is_other_part_inside`] (and on
/// the face for [`sparse_face_material`])…
const MIN_SPLIT_PROBES: usize = 10;
/// …and the most of those outside that may show the material inside.
const SPLIT_SAME: f64 = 0.25;

/// Whether each of `ends` (indices into `prep.ends`; an end whose contour
/// is unseen while the long sides run on past it) has another part's face
/// beyond it: the probes just beyond the end ([`EndCheck::beyond`]) and
/// along the middle of the sides' extension (at least [`BEYOND_SEEN`] in
/// view) show one material ([`HOLE_RING_SAME`] of them) that is not the
/// face's own. The sides running on are that part's,
/// lying end to end with this one over its end (a slat whose end is hidden
/// under another slat along it), not this part's continuation — a shorter
/// part taken inside a longer one finds its own material running on.
pub(super) fn other_face_beyond_ends(
    h: &Homography,
    prep: &Prepared,
    image: &RgbImage,
    ends: &[usize],
) -> bool {
    let proj = projector(h.matrix());
    // the face's material, measured once and only when the probes beyond
    // show another part (it takes the most probes)
    let mut fc: Option<Option<colour::ColourSample>> = None;
    !ends.is_empty()
        && ends.iter().all(|&i| {
            let e = &prep.ends[i];
            // just beyond the end, and along the middle of the extension
            let (n, mid) = ([e.out[1], -e.out[0]], 0.5 * (e.across.0 + e.across.1));
            let along = prep.extensions[e.ext.0..e.ext.1]
                .iter()
                .map(|s| [s.p[0] + mid * n[0], s.p[1] + mid * n[1]]);
            let pts: Vec<[f64; 2]> = e
                .beyond
                .iter()
                .copied()
                .chain(along)
                .filter_map(&proj)
                .filter(|&q| in_image(image, q))
                .collect();
            if pts.len() < BEYOND_SEEN {
                return false;
            }
            let Some(other) = colour::measure(image, &pts) else {
                return false;
            };
            // …and that part as wide as this one: just outside the sides'
            // extension it is not, nor this part's face running on beside
            // it, just outside or inside them
            let off_side = |f: f64| -> Vec<[f64; 2]> {
                let off = -mid.signum() * f * e.width();
                prep.extensions[e.ext.0..e.ext.1]
                    .iter()
                    .filter_map(|s| proj([s.p[0] + off * n[0], s.p[1] + off * n[1]]))
                    .filter(|&q| in_image(image, q))
                    .collect()
            };
            let outside = off_side(OUTSIDE_SIDE);
            let few = |c: &colour::ColourSample, q: &[[f64; 2]]| {
                count_same_material(image, c, q) as f64 <= SPLIT_SAME * q.len() as f64
            };
            if (count_same_material(image, &other, &pts) as f64) < HOLE_RING_SAME * pts.len() as f64
                || !few(&other, &outside)
            {
                return false;
            }
            let Some(face) = *fc.get_or_insert_with(|| sparse_face_material(h, prep, image)) else {
                return false;
            };
            let hsv = |c: &colour::ColourSample| (c.hue_deg, c.saturation, c.intensity / 255.0);
            !same_material(&face, hsv(&other), false)
                && !same_material(&other, hsv(&face), false)
                && few(&face, &outside)
                && few(&face, &off_side(-OUTSIDE_SIDE))
        })
}

/// Probes of a predicted hole's middle, in hole sizes from its centre.
const HOLE_MIDDLE: f64 = 0.35;
/// Fraction of the ring showing the face's material, and of the middle not
/// showing it, for a hole to be seen.
const HOLE_RING_SAME: f64 = 0.75;

/// Whether the holes of `prep` seen under `h` (at least [`HOLE_SEEN`] of
/// their contour supported, `sample_hit`) are ringed by two materials: a
/// part is of one material, so a candidate whose seen holes lie in faces of
/// different colours — two holes of each at least — spans two parts (a
/// slat laid over the ends of two slats lying end to end). A ring counts
/// only when it is of one colour itself ([`HOLE_RING_SAME`] of its probes):
/// a ring crossed by an edge of an occluder or a shadow proves nothing.
pub(super) fn two_materials(
    h: &Homography,
    prep: &Prepared,
    image: &RgbImage,
    sample_hit: &[bool],
) -> bool {
    if prep.holes.len() < 4 {
        return false;
    }
    let proj = projector(h.matrix());
    let mut rings: Vec<colour::ColourSample> = Vec::new();
    for hole in &prep.holes {
        let (a, b) = hole.range;
        let seen = sample_hit[a..b].iter().filter(|&&x| x).count();
        if (seen as f64) < HOLE_SEEN * (b - a) as f64 {
            continue;
        }
        let pts: Vec<[f64; 2]> = hole
            .ring
            .iter()
            .filter_map(|&p| proj(p))
            .filter(|&q| in_image(image, q))
            .collect();
        if pts.len() < 6 {
            continue;
        }
        let Some(ring) = colour::measure(image, &pts) else {
            continue;
        };
        let alike = count_same_material(image, &ring, &pts);
        // chromatic rings only: a grey or white face half in shadow keeps
        // no hue to tell it by, only an intensity that the shadow changes
        if ring.saturation >= colour::SATURATED
            && (alike as f64) >= HOLE_RING_SAME * pts.len() as f64
        {
            rings.push(ring);
        }
    }
    let hsv = |c: &colour::ColourSample| (c.hue_deg, c.saturation, c.intensity / 255.0);
    let alike = |a: &colour::ColourSample, b: &colour::ColourSample| {
        same_material(a, hsv(b), false) || same_material(b, hsv(a), false)
    };
    // each material around two holes at least: one hole ringed otherwise
    // may be a hole of a part over this one, bolted through it
    let around = |a: &colour::ColourSample| rings.iter().filter(|b| alike(a, b)).count();
    rings.iter().enumerate().any(|(i, a)| {
        rings[i + 1..]
            .iter()
            .any(|b| !alike(a, b) && around(a) >= 2 && around(b) >= 2)
    })
}

/// A hole counts as seen when at least this fraction of its contour is supported.
const HOLE_SEEN: f64 = 0.7;

/// The edges on the part's top face under a candidate's pose.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct FaceEvidence {
    /// Interior probes in the image and not under or next to another
    /// detection…
    pub(super) probes: usize,
    /// …of which this many have an edge within one pixel.
    pub(super) textured: usize,
}

/// A part's top face is plain: when more than this fraction of its interior
/// probes (not under another detection) has an edge within a pixel, the
/// "face" is texture (wood, cloth, clutter, a textured unknown object), not a
/// part. An occluder's boundary crossing the face touches far fewer.
const MAX_TEXTURED: f64 = 0.4;
/// The texture test needs at least this many probes.
pub(super) const MIN_FACE_PROBES: usize = 20;

/// The edges on the top face of `prep` under `h`: its interior probes
/// ([`interior_probes`](super::prepare::interior_probes)) in the image, leaving out those
/// [`near_hidden`] (under another detection, or along its boundary, walls
/// and shadow: beside a small piece of face in view they would pass for
/// texture), and how many of them have an edge pixel within one pixel.
pub(super) fn face_evidence(
    h: &Homography,
    prep: &Prepared,
    omap: &OrientationMap,
    hidden: &dyn Fn([f64; 2]) -> bool,
) -> FaceEvidence {
    let proj = projector(h.matrix());
    let mut f = FaceEvidence::default();
    for &p in &prep.interior {
        let Some(q) = proj(p) else { continue };
        if q[0] < 1.0
            || q[1] < 1.0
            || q[0] > omap.width as f64 - 2.0
            || q[1] > omap.height as f64 - 2.0
            || near_hidden(hidden, q)
        {
            continue;
        }
        f.probes += 1;
        f.textured += usize::from(omap.any_edge(q[0], q[1]));
    }
    f
}

/// Whether the face of `prep` under `h` near one of its ends — the
/// interior probes within [`END_REGION`] of the line's length from it, in
/// view and not near a `hidden` place, [`MIN_END_PROBES`] at least — is
/// texture (more than [`MAX_TEXTURED`] of them with an edge within a pixel)
/// and mostly not of the face's material (less than half of them, the face
/// measured over all the interior probes), on a textured table (more than
/// [`TABLE_TEXTURED`] of the probes [`OUTSIDE_PX`] outside the long sides
/// with an edge within a pixel): the candidate runs on past the part's real
/// end over the table, whose lines happen to fall on its sides. On a plain
/// table such "texture" is an occluder's own structure (a spanner's ring,
/// a nut's wall) lying over the part's end.
pub(super) fn textured_end(
    h: &Homography,
    prep: &Prepared,
    omap: &OrientationMap,
    image: &RgbImage,
    hidden: &dyn Fn([f64; 2]) -> bool,
) -> bool {
    let proj = projector(h.matrix());
    let in_open = |p: [f64; 2]| proj(p).filter(|&q| in_image(image, q) && !near_hidden(hidden, q));
    let textured = |pts: &[[f64; 2]], frac: f64| {
        pts.len() >= MIN_END_PROBES
            && pts.iter().filter(|q| omap.any_edge(q[0], q[1])).count() as f64
                > frac * pts.len() as f64
    };
    // the table's texture, looked at only once an end region is texture
    // (most candidates have none)
    let table_textured = || {
        let outside: Vec<[f64; 2]> = outside_sides(prep).filter_map(in_open).collect();
        textured(&outside, TABLE_TEXTURED)
    };
    let mut table: Option<bool> = None;
    let mut fc: Option<Option<colour::ColourSample>> = None;
    prep.ends.iter().any(|e| {
        if !e.of_elongated_part() {
            return false;
        }
        let region: Vec<[f64; 2]> = end_region(prep, e, END_REGION)
            .filter_map(in_open)
            .collect();
        if !textured(&region, MAX_TEXTURED) || !*table.get_or_insert_with(table_textured) {
            return false;
        }
        let Some(face) = *fc.get_or_insert_with(|| face_material(h, prep, image, hidden)) else {
            return false;
        };
        2 * count_same_material(image, &face, &region) < region.len()
    })
}

/// Whether the face of `prep` under `h` near one of its ends (the probes
/// [`textured_end`] takes there) shows the table: the table beside that end,
/// measured [`OUTSIDE_PX`] outside the long sides within [`TABLE_NEAR_END`]
/// of the line's length from it, is plain (at least [`PLAIN_TABLE`] of those
/// probes of its majority colour) and of another material than the face,
/// and at least [`TABLE_AT_END`] of the end region's probes are of the
/// table's material while less than [`FACE_AT_END`] are of the face's.
/// Nothing lies over the part there — an occluder would show its own colour
/// — so the part does not reach there: a slat placed a hole off along a
/// shorter stretch of one, its end over bare table. (The table is measured
/// beside the end, not along the whole part: other parts lying beside its
/// middle would make the table look mixed.)
pub(super) fn table_at_end(
    h: &Homography,
    prep: &Prepared,
    image: &RgbImage,
    hidden: &dyn Fn([f64; 2]) -> bool,
) -> bool {
    let proj = projector(h.matrix());
    let in_open = |p: [f64; 2]| proj(p).filter(|&q| in_image(image, q) && !near_hidden(hidden, q));
    // the face's material, measured once (lazily: most ends show no table)
    let mut fc: Option<Option<colour::ColourSample>> = None;
    prep.ends.iter().filter(|e| e.of_elongated_part()).any(|e| {
        let region: Vec<[f64; 2]> = end_region(prep, e, TABLE_END_REGION)
            .filter_map(in_open)
            .collect();
        if region.len() < MIN_END_PROBES {
            return false;
        }
        let near_end = |p: &[f64; 2]| {
            let a = -((p[0] - e.at[0]) * e.out[0] + (p[1] - e.at[1]) * e.out[1]);
            a <= TABLE_NEAR_END * e.length
        };
        let outside: Vec<[f64; 2]> = outside_sides(prep)
            .filter(near_end)
            .filter_map(in_open)
            .collect();
        if outside.len() < MIN_END_PROBES {
            return false;
        }
        let Some(table) = colour::measure(image, &outside) else {
            return false;
        };
        if (count_same_material(image, &table, &outside) as f64)
            < PLAIN_TABLE * outside.len() as f64
        {
            return false;
        }
        let Some(face) = *fc.get_or_insert_with(|| face_material(h, prep, image, hidden)) else {
            return false;
        };
        // a face the table's colour cannot be told from it
        if same_material(
            &table,
            (face.hue_deg, face.saturation, face.intensity / 255.0),
            false,
        ) {
            return false;
        }
        let n = region.len() as f64;
        count_same_material(image, &table, &region) as f64 >= TABLE_AT_END * n
            && (count_same_material(image, &face, &region) as f64) < FACE_AT_END * n
    })
}

/// Probes [`OUTSIDE_PX`] outside the long sides of `prep`, one per side
/// sample, reference frame: where the table beside the part shows.
fn outside_sides(prep: &Prepared) -> impl Iterator<Item = [f64; 2]> + '_ {
    prep.sides.iter().flat_map(|sd| {
        (0..sd.range.1 - sd.range.0).map(move |k| {
            let a = k as f64 * sd.step;
            [
                sd.p0[0] + a * sd.t[0] + OUTSIDE_PX * sd.out[0],
                sd.p0[1] + a * sd.t[1] + OUTSIDE_PX * sd.out[1],
            ]
        })
    })
}

/// The interior probes of `prep` within `reach` of the line's length in
/// from the end `e`, reference frame.
fn end_region<'a>(
    prep: &'a Prepared,
    e: &'a EndCheck,
    reach: f64,
) -> impl Iterator<Item = [f64; 2]> + 'a {
    prep.interior.iter().copied().filter(move |p| {
        let a = -((p[0] - e.at[0]) * e.out[0] + (p[1] - e.at[1]) * e.out[1]);
        (0.0..=reach * e.length).contains(&a)
    })
}

/// See [`table_at_end`]: its end region reaches this fraction of the
/// line's length in from the end (a 7-hole slat placed a hole off has a
/// seventh of its length beyond the real end)…
const TABLE_END_REGION: f64 = 0.12;
/// …the table is measured beside the sides within this fraction of the
/// line's length from the end…
const TABLE_NEAR_END: f64 = 0.4;
/// …and is plain when this
/// fraction of its probes is of one material…
const PLAIN_TABLE: f64 = 0.8;
/// …and an end region shows it on at least this fraction of its probes…
const TABLE_AT_END: f64 = 0.5;
/// …and the face on less than this fraction.
const FACE_AT_END: f64 = 0.35;

/// An opening through a part seen whole or accepted, in the image: where
/// what lies under that part shows through it (see [`Prepared::openings`]).
pub(super) struct Opening {
    /// The opening's polygon, image frame.
    pub(super) polygon: Vec<[f64; 2]>,
    /// The material of the part it goes through (its walls show inside it
    /// from an oblique view), when measured.
    pub(super) material: Option<colour::ColourSample>,
}

/// The openings of part `prep` under `h`, with the part's material (its
/// interior probes in view, nothing left out).
pub(super) fn openings_of(h: &Homography, prep: &Prepared, image: &RgbImage) -> Vec<Opening> {
    if prep.openings.is_empty() {
        return Vec::new();
    }
    let material = face_material(h, prep, image, &|_| false);
    let proj = projector(h.matrix());
    prep.openings
        .iter()
        .filter_map(|o| {
            let polygon: Vec<[f64; 2]> = o.iter().filter_map(|&p| proj(p)).collect();
            (polygon.len() == o.len()).then_some(Opening { polygon, material })
        })
        .collect()
}

/// Whether the face of `prep` under `h` — of a chromatic material, measured
/// where it is in view and not `hidden` — fails to show through the
/// openings of other parts seen whole or accepted (`openings`) that it
/// would lie under: of its interior probes inside them (at least
/// [`MIN_THROUGH_PROBES`]), less than [`THROUGH_SAME`] show its material and
/// more than [`THROUGH_OTHER`] neither its material nor the opening's part's
/// own (its walls). The candidate runs on under that part where the part's
/// bore shows the table instead — a longer slat taken for one whose end
/// lies under a tyre.
pub(super) fn missing_through_opening(
    h: &Homography,
    prep: &Prepared,
    image: &RgbImage,
    openings: &[&Opening],
    hidden: &dyn Fn([f64; 2]) -> bool,
) -> bool {
    if openings.is_empty() {
        return false;
    }
    let proj = projector(h.matrix());
    let inside: Vec<([f64; 2], usize)> = prep
        .interior
        .iter()
        .filter_map(|&p| proj(p))
        .filter(|&q| in_image(image, q))
        .filter_map(|q| {
            openings
                .iter()
                .position(|o| inside_polygon(&o.polygon, q))
                .map(|k| (q, k))
        })
        .collect();
    if inside.len() < MIN_THROUGH_PROBES {
        return false;
    }
    let Some(face) = face_material(h, prep, image, hidden) else {
        return false;
    };
    // an achromatic face in the opening's shadow is not told from the table
    if face.saturation < colour::SATURATED {
        return false;
    }
    let (mut same, mut other) = (0usize, 0usize);
    for &(q, k) in &inside {
        let px = image.get_pixel(q[0].round() as u32, q[1].round() as u32).0;
        let hsv = colour::rgb_to_hsv(px);
        if same_material(&face, hsv, false) {
            same += 1;
        } else if !openings[k]
            .material
            .is_some_and(|m| same_material(&m, hsv, false))
        {
            other += 1;
        }
    }
    let n = inside.len() as f64;
    (same as f64) < THROUGH_SAME * n && other as f64 > THROUGH_OTHER * n
}

/// Interior probes inside openings [`missing_through_opening`] needs…
const MIN_THROUGH_PROBES: usize = 8;
/// …of which less than this fraction shows the face's material…
const THROUGH_SAME: f64 = 0.2;
/// …and more than this fraction another material than the opening's part's.
const THROUGH_OTHER: f64 = 0.6;

/// A hole through a part accepted or seen whole, with its contour seen:
/// what lies under the part there shows through it, as through a tyre's
/// bore (see [`missing_through_hole`]).
pub(super) struct HoleWindow {
    /// Probes inside the hole, image frame (the first at its centre).
    pub(super) probes: Vec<[f64; 2]>,
    /// The hole's radius in the image, pixels (about).
    pub(super) radius_px: f64,
    /// The material of the part it goes through (its wall shows inside it
    /// from an oblique view), when measured.
    pub(super) material: Option<colour::ColourSample>,
}

/// A hole's contour is seen when at least this fraction of its samples has
/// edge support.
const HOLE_WINDOW_SEEN: f64 = 0.6;

/// The holes of part `prep` under `h` whose contour the image shows, as
/// windows onto what lies under it.
pub(super) fn hole_windows_of(
    h: &Homography,
    prep: &Prepared,
    omap: &OrientationMap,
    image: &RgbImage,
) -> Vec<HoleWindow> {
    if prep.holes.is_empty() {
        return Vec::new();
    }
    let seen = super::evidence::hole_support(h, prep, omap);
    let proj = projector(h.matrix());
    let mut material = None;
    let mut out = Vec::new();
    for hole in &prep.holes {
        let (a, b) = hole.range;
        let hits = seen[a..b].iter().filter(|&&x| x).count();
        if b <= a || (hits as f64) < HOLE_WINDOW_SEEN * (b - a) as f64 {
            continue;
        }
        let probes: Vec<[f64; 2]> = hole.window.iter().filter_map(|&p| proj(p)).collect();
        if probes.len() != hole.window.len() || !probes.iter().all(|&q| in_image(image, q)) {
            continue;
        }
        let radius_px = probes[1..]
            .iter()
            .map(|&q| dist(q, probes[0]))
            .fold(0.0, f64::max)
            / HOLE_WINDOW;
        if material.is_none() {
            material = Some(face_material(h, prep, image, &|_| false));
        }
        out.push(HoleWindow {
            probes,
            radius_px,
            material: material.flatten(),
        });
    }
    out
}

/// Whether the face of `prep` under `h` (image outline `outline`) — of a
/// chromatic material, measured where it is in view and not `hidden` —
/// fails to show through a hole of a part over it (`windows`): a hole lying
/// deep inside the outline (its centre at least [`WINDOW_DEPTH`] hole radii
/// in) whose probes show neither the face's material (fewer than
/// [`THROUGH_SAME`]) nor that part's own (more than [`THROUGH_OTHER`]).
/// The part seen through the hole lies over this one there, or this one is
/// not there: a longer slat running on under a slat whose hole shows the
/// table.
pub(super) fn missing_through_hole(
    h: &Homography,
    prep: &Prepared,
    image: &RgbImage,
    outline: &[[f64; 2]],
    windows: &[&HoleWindow],
    hidden: &dyn Fn([f64; 2]) -> bool,
) -> bool {
    let depth = |q: [f64; 2]| {
        (0..outline.len())
            .map(|i| segment_distance(outline[i], outline[(i + 1) % outline.len()], q))
            .fold(f64::INFINITY, f64::min)
    };
    // the part's own holes, centre and radius in the image: where one lies
    // under the window, the window shows what lies under both
    let proj = projector(h.matrix());
    let own: Vec<([f64; 2], f64)> = prep
        .holes
        .iter()
        .filter_map(|hole| {
            let c = proj(hole.window[0])?;
            let r = hole.window[1..]
                .iter()
                .filter_map(|&p| proj(p))
                .map(|q| dist(q, c))
                .fold(0.0, f64::max)
                / HOLE_WINDOW;
            Some((c, r))
        })
        .collect();
    let inside: Vec<&HoleWindow> = windows
        .iter()
        .copied()
        .filter(|w| {
            let c = w.probes[0];
            inside_polygon(outline, c)
                && depth(c) >= WINDOW_DEPTH * w.radius_px
                && own.iter().all(|&(o, r)| dist(o, c) > r + w.radius_px)
        })
        .collect();
    if inside.is_empty() {
        return false;
    }
    let Some(face) = face_material(h, prep, image, hidden) else {
        return false;
    };
    if face.saturation < colour::SATURATED {
        return false;
    }
    inside.iter().any(|w| {
        let (mut same, mut other) = (0usize, 0usize);
        for q in &w.probes {
            let px = image.get_pixel(q[0].round() as u32, q[1].round() as u32).0;
            let hsv = colour::rgb_to_hsv(px);
            if same_material(&face, hsv, false) {
                same += 1;
            } else if !w.material.is_some_and(|m| same_material(&m, hsv, false)) {
                other += 1;
            }
        }
        let n = w.probes.len() as f64;
        (same as f64) < THROUGH_SAME * n && other as f64 > THROUGH_OTHER * n
    })
}

/// A hole [`missing_through_hole`] looks through lies at least this many
/// of its radii inside the candidate's outline.
const WINDOW_DEPTH: f64 = 1.5;

/// Of the model contour samples of `prep` under `h` with edge support, the
/// fraction lying within [`BORROWED_PX`] of one of the `outlines` (parts
/// seen whole) that `counts` (asked once per outline at most, and only for
/// one some support lies on): edges those parts' boundaries explain.
pub(super) fn borrowed_support(
    h: &Homography,
    prep: &Prepared,
    omap: &OrientationMap,
    outlines: &[&[[f64; 2]]],
    mut counts: impl FnMut(usize) -> bool,
) -> f64 {
    let hit = super::evidence::sample_support_unclaimed(h, prep, omap, None);
    let proj = projector(h.matrix());
    // each outline's box grown by the reach, for a quick test first
    let boxes: Vec<[f64; 4]> = outlines
        .iter()
        .map(|o| {
            let [x0, y0, x1, y1] = outline_box(o);
            let r = BORROWED_PX;
            [x0 - r, y0 - r, x1 + r, y1 + r]
        })
        .collect();
    let on = |k: usize, q: [f64; 2]| {
        let o = outlines[k];
        in_box(&boxes[k], q)
            && (0..o.len()).any(|i| segment_distance(o[i], o[(i + 1) % o.len()], q) <= BORROWED_PX)
    };
    let (mut supported, mut borrowed) = (0usize, 0usize);
    for (s, &hit) in prep.samples.iter().zip(&hit) {
        if !hit {
            continue;
        }
        supported += 1;
        if let Some(q) = proj(s.p) {
            if (0..outlines.len()).any(|k| on(k, q) && counts(k)) {
                borrowed += 1;
            }
        }
    }
    borrowed as f64 / supported.max(1) as f64
}

/// See [`borrowed_support`], pixels.
const BORROWED_PX: f64 = 1.5;

/// Reach of [`textured_end`]'s end region, fraction of the line's length:
/// a 7-hole slat taken over a 5-hole one runs on a seventh of its length
/// past each real end, and a region reaching much further in holds as much
/// of the real part's face as of the table. Measured over seventeen seed
/// sets: 0.12, 0.15 and 0.2 take 2–3 false detections fewer than 0.3 (a
/// 7-hole slat over a 5-hole one on a tartan cloth whose stripes run along
/// it) and find 1–2 more.
const END_REGION: f64 = 0.15;
/// Probes [`textured_end`] needs in an end region and outside the sides.
const MIN_END_PROBES: usize = 8;
/// [`textured_end`] looks at the table this far outside the part's sides
/// (beyond its own wall and shadow), reference pixels…
const OUTSIDE_PX: f64 = 14.0;
/// …and takes it for textured when more than this fraction of the probes
/// there has an edge within a pixel.
const TABLE_TEXTURED: f64 = 0.3;
/// Whether `q` is `hidden` or within [`OCCLUDER_MARGIN_PX`] of a hidden
/// place: an occluder's boundary, walls and shadow lie next to it, so the
/// face tests leave such probes out.
fn near_hidden(hidden: &dyn Fn([f64; 2]) -> bool, q: [f64; 2]) -> bool {
    let r = OCCLUDER_MARGIN_PX;
    [[0.0, 0.0], [r, 0.0], [-r, 0.0], [0.0, r], [0.0, -r]]
        .iter()
        .any(|d| hidden([q[0] + d[0], q[1] + d[1]]))
}

/// Reach of [`near_hidden`], pixels.
const OCCLUDER_MARGIN_PX: f64 = 5.0;

impl FaceEvidence {
    /// Whether the face is texture rather than a part's plain top face.
    pub(super) fn textured(&self) -> bool {
        self.probes >= MIN_FACE_PROBES && self.textured as f64 > MAX_TEXTURED * self.probes as f64
    }
}

/// Whether an end of `prep` under `h` is unseen while the image shows the
/// part's next hole beyond it ([`EndCheck::next_hole`]: an image ellipse of
/// the projected size, within a third of it of the projected centre, not
/// `hidden` under another detection): the part is longer than the model
/// there (a 3-hole slat taken inside a longer one, or a slat placed one
/// hole off along itself). `sample_hit`: the model samples supported.
pub(super) fn hole_beyond_end(
    h: &Homography,
    prep: &Prepared,
    ev: &ImageEvidence<'_>,
    sample_hit: &[bool],
    hidden: &dyn Fn([f64; 2]) -> bool,
    ids: &mut Vec<u32>,
) -> bool {
    prep.ends.iter().any(|e| {
        let Some((c, r)) = e.next_hole else {
            return false;
        };
        if !end_unseen(e, sample_hit) {
            return false;
        }
        let (Some(pc), Some(pa), Some(pb)) = (
            h.apply_xy(c),
            h.apply_xy([c[0] + r, c[1]]),
            h.apply_xy([c[0], c[1] + r]),
        ) else {
            return false;
        };
        if hidden(pc) {
            return false;
        }
        let size = (dist(pc, pa) * dist(pc, pb)).sqrt();
        ev.grid.conics_near(pc, ids);
        ids.iter().any(|&k| {
            let ic = &ev.prims.conics[k as usize];
            let ratio = ic.size() / size.max(1e-9);
            dist(ic.ellipse.center, pc) <= (0.35 * size).max(1.5) && (0.75..=1.33).contains(&ratio)
        })
    })
}

/// A stretch of a long side left unexplained counts when it holds at least
/// this fraction of the side's samples (and at least three).
const UNEXPLAINED_RUN: f64 = 0.15;

/// Whether an end of a long side of `prep` under `h` is missing without an
/// occluder to hide it. Walking from each end of the side inward to its
/// first supported sample, the samples there are hidden (`hidden(q)`: under
/// another detection, or off the image) or unseen. When at least
/// [`UNEXPLAINED_RUN`] of the side is unseen, something must explain it:
/// - the side goes from supported to hidden under another detection and then
///   on to unseen: the part would come out from under that detection into
///   plain view, and nothing covers it there — contradicted;
/// - the side goes from supported straight to unseen where an edge crosses
///   the part just inside its side but none shows just outside it: that is
///   a shorter part's end contour (an occluder's edge would run on across
///   the side, as in [`shorter_end_inside`]) — contradicted;
/// - otherwise (an occluder's edge crossing, or no edge at all: a weak
///   contour next to a stronger one) the end is not held against the part.
///
/// This is a short slat's sides with a detection or another slat next to
/// its end taken for a longer slat.
pub(super) fn unexplained_side_end(
    h: &Homography,
    prep: &Prepared,
    omap: &OrientationMap,
    hidden: &dyn Fn([f64; 2]) -> bool,
) -> bool {
    #[derive(Clone, Copy, PartialEq)]
    enum Seen {
        Supported,
        Hidden,
        Unseen,
    }
    let proj = projector(h.matrix());
    let at = |p: [f64; 2], t: [f64; 2]| -> Option<([f64; 2], u8)> {
        let a = proj(p)?;
        let b = proj([p[0] + t[0], p[1] + t[1]])?;
        let normal = fast_atan2(b[1] - a[1], b[0] - a[0]) + std::f64::consts::FRAC_PI_2;
        Some((a, orientation_bin(normal)))
    };
    let (w, hgt) = (omap.width as f64, omap.height as f64);
    let mut seen = Vec::new();
    for side in &prep.sides {
        seen.clear();
        for s in &prep.samples[side.range.0..side.range.1] {
            seen.push(match at(s.p, s.t) {
                None => Seen::Hidden,
                Some((q, _)) if q[0] < 2.0 || q[1] < 2.0 || q[0] > w - 3.0 || q[1] > hgt - 3.0 => {
                    Seen::Hidden
                }
                Some((q, _)) if hidden(q) => Seen::Hidden,
                Some((q, bin)) if omap.support(q[0], q[1], bin, None) => Seen::Supported,
                Some(_) => Seen::Unseen,
            });
        }
        let m = seen.len();
        let Some(first) = seen.iter().position(|&x| x == Seen::Supported) else {
            continue;
        };
        let last = seen
            .iter()
            .rposition(|&x| x == Seen::Supported)
            .unwrap_or(first);
        let need = (UNEXPLAINED_RUN * m as f64).max(3.0);
        // (run from the end, index of the supported sample, index next to it)
        for (run, inner, next) in [
            (&seen[..first], first, first.wrapping_sub(1)),
            (&seen[last + 1..], last, last + 1),
        ] {
            let unseen = run.iter().filter(|&&x| x == Seen::Unseen).count();
            if (unseen as f64) < need || next >= m {
                continue;
            }
            if seen[next] == Seen::Hidden {
                return true;
            }
            // the occluder's edge: just outside the side, near the transition
            let pos = (0.5 * (inner + next) as f64 + 0.5) * side.step;
            let tp = [side.p0[0] + pos * side.t[0], side.p0[1] + pos * side.t[1]];
            let crossing = |sign: f64| {
                [3.0, 6.0, 9.0]
                    .iter()
                    .filter(|&&r| {
                        [-6.0, -3.0, 0.0, 3.0, 6.0].iter().any(|&a: &f64| {
                            let p = [
                                tp[0] + sign * r * side.out[0] + a * side.t[0],
                                tp[1] + sign * r * side.out[1] + a * side.t[1],
                            ];
                            at(p, side.t).is_some_and(|(q, bin)| omap.crossing(q[0], q[1], bin))
                        })
                    })
                    .count()
                    >= 2
            };
            if crossing(-1.0) && !crossing(1.0) {
                return true;
            }
        }
    }
    false
}

/// The outlines of the well-seen candidates `neighbours` (index, outline)
/// other than candidate `ci` that lie beside `outline`, overlapping it by
/// less than [`NEIGHBOUR_OVERLAP`]: laid end to end with it, or over its end
/// (bolted through its last hole), but not a longer part it lies inside or
/// the same part placed a hole off, which share most of its face.
pub(super) fn beside<'a>(
    outline: &[[f64; 2]],
    ci: usize,
    neighbours: &'a [(usize, Vec<[f64; 2]>)],
) -> Vec<&'a [[f64; 2]]> {
    neighbours
        .iter()
        .filter(|(i, poly)| *i != ci && outline_overlap(outline, poly) < NEIGHBOUR_OVERLAP)
        .map(|(_, poly)| poly.as_slice())
        .collect()
}

/// Intersection over union of two image polygons, estimated on a grid of
/// 24 × 24 points over their common bounding box (0 when they do not meet).
pub(super) fn outline_overlap(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    outline_overlap_nesting(a, b).0
}

/// [`outline_overlap`], and the intersection over the smaller polygon's
/// area (1 when one lies inside the other), from the one grid.
pub(super) fn outline_overlap_nesting(a: &[[f64; 2]], b: &[[f64; 2]]) -> (f64, f64) {
    if a.len() < 3 || b.len() < 3 {
        return (0.0, 0.0);
    }
    let (ba, bb) = (outline_box(a), outline_box(b));
    if ba[2] < bb[0] || bb[2] < ba[0] || ba[3] < bb[1] || bb[3] < ba[1] {
        return (0.0, 0.0);
    }
    let (x0, y0) = (ba[0].min(bb[0]), ba[1].min(bb[1]));
    let (x1, y1) = (ba[2].max(bb[2]), ba[3].max(bb[3]));
    const N: usize = 24;
    let (mut both, mut either, mut in_a, mut in_b) = (0usize, 0usize, 0usize, 0usize);
    // Row by row: where each polygon's edges cross the row (the very
    // crossings `inside_polygon` computes), then a grid point is inside when
    // an odd number of them lie to its right. Measured: point by point this
    // took ~3 % of recognition time.
    let (mut ca, mut cb) = (Vec::new(), Vec::new());
    for j in 0..N {
        let y = y0 + (j as f64 + 0.5) / N as f64 * (y1 - y0);
        row_crossings(a, y, &mut ca);
        row_crossings(b, y, &mut cb);
        if ca.is_empty() && cb.is_empty() {
            continue;
        }
        for i in 0..N {
            let x = x0 + (i as f64 + 0.5) / N as f64 * (x1 - x0);
            let odd = |c: &[f64]| c.iter().filter(|&&cx| x < cx).count() % 2 == 1;
            let (ia, ib) = (odd(&ca), odd(&cb));
            both += usize::from(ia && ib);
            either += usize::from(ia || ib);
            in_a += usize::from(ia);
            in_b += usize::from(ib);
        }
    }
    if either == 0 {
        (0.0, 0.0)
    } else {
        (
            both as f64 / either as f64,
            both as f64 / in_a.min(in_b).max(1) as f64,
        )
    }
}

/// The x of every crossing of the edges of `poly` with the row at `y`, as
/// [`inside_polygon`] finds them.
fn row_crossings(poly: &[[f64; 2]], y: f64, out: &mut Vec<f64>) {
    out.clear();
    let n = poly.len();
    for k in 0..n {
        let (a, b) = (poly[k], poly[(k + 1) % n]);
        if (a[1] > y) != (b[1] > y) {
            out.push(a[0] + (y - a[1]) / (b[1] - a[1]) * (b[0] - a[0]));
        }
    }
}

/// Largest distance between the images of the outline vertices under `a` and
/// under `b`, pixels (infinite when a vertex cannot be mapped).
pub(super) fn pose_distance(a: &Homography, b: &Homography, outline: &[[f64; 2]]) -> f64 {
    outline
        .iter()
        .map(|&p| match (a.apply_xy(p), b.apply_xy(p)) {
            (Some(u), Some(v)) => dist(u, v),
            _ => f64::INFINITY,
        })
        .fold(0.0, f64::max)
}

/// Whether the outline `outline` lies under `a` and under `b` within
/// `limit` pixels of itself, as regions: every mapped vertex of either lies
/// nearer than `limit` to the other's mapped boundary (a vertex that cannot
/// be mapped is infinitely far). A symmetric part turned onto itself (a nut
/// by 60°, a slat by 180°) lies where it lay.
///
/// The same answer as `outline_distance(a, b, outline) < limit` (the test
/// below keeps that definition; they may differ only by rounding, for a
/// distance within an ulp of the limit) at a fraction of the cost: poses
/// whose vertices lie within `limit` of one another are settled at once;
/// otherwise a vertex is settled at the first boundary segment nearer than
/// `limit`, the search starting next to where the vertex before it was
/// settled, and the first vertex too far settles the answer. Measured: the
/// exhaustive distance was 4.7 % of recognition on the scene2 kind, as
/// duplicate tests compare thousands of poses.
pub(super) fn outlines_within(
    a: &Homography,
    b: &Homography,
    outline: &[[f64; 2]],
    limit: f64,
) -> bool {
    // the mapped outlines on the stack when short (part outlines are
    // polygons of a few vertices; a heap allocation cost more than the test)
    const ON_STACK: usize = 32;
    let n = outline.len();
    if n == 0 {
        return 0.0 < limit;
    }
    // squared distances, no `hypot` (no distance is below a limit ≤ 0)
    if limit.is_nan() || limit <= 0.0 {
        return false;
    }
    let map = |h: &Homography, out: &mut [[f64; 2]]| -> bool {
        outline
            .iter()
            .zip(out.iter_mut())
            .all(|(&p, o)| h.apply_xy(p).map(|q| *o = q).is_some())
    };
    let mut stack = [[0.0; 2]; 2 * ON_STACK];
    let mut heap = Vec::new();
    let buf: &mut [[f64; 2]] = if n <= ON_STACK {
        &mut stack[..2 * n]
    } else {
        heap.resize(2 * n, [0.0; 2]);
        &mut heap
    };
    let (pa, pb) = buf.split_at_mut(n);
    if !(map(a, pa) && map(b, pb)) {
        return false;
    }
    let limit2 = limit * limit;
    // alike poses, the usual case: each vertex lies within `limit` of its
    // own image under the other pose, a point of the other's boundary
    let d2 = |p: [f64; 2], q: [f64; 2]| (p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2);
    if pa.iter().zip(pb.iter()).all(|(&p, &q)| d2(p, q) < limit2) {
        return true;
    }
    // every vertex of `pts` near a segment of `poly`: the search for vertex
    // i starts at the segment the vertex before it was near, shifted by one
    // (segments i + s, i + s − 1, i + s + 1, …), so a part turned onto
    // itself (a slat by 180°) finds it at once as well
    let all_near = |pts: &[[f64; 2]], poly: &[[f64; 2]]| {
        let mut shift = 0;
        pts.iter().enumerate().all(|(i, &q)| {
            (0..n).any(|k| {
                let j = if k % 2 == 0 {
                    (i + shift + k / 2) % n
                } else {
                    (i + shift + n - k.div_ceil(2)) % n
                };
                let hit = segment_distance_squared(poly[j], poly[(j + 1) % n], q) < limit2;
                if hit {
                    shift = (j + n - i) % n;
                }
                hit
            })
        })
    };
    all_near(pa, pb) && all_near(pb, pa)
}

/// How far apart the outline `outline` lies under `a` and under `b`, as
/// regions: the largest distance of a mapped vertex of either from the
/// other's mapped boundary, pixels (infinite when a vertex cannot be
/// mapped); the definition [`outlines_within`] answers against a limit.
#[cfg(test)]
pub(super) fn outline_distance(a: &Homography, b: &Homography, outline: &[[f64; 2]]) -> f64 {
    let map = |h: &Homography| -> Option<Vec<[f64; 2]>> {
        outline.iter().map(|&p| h.apply_xy(p)).collect()
    };
    let (Some(pa), Some(pb)) = (map(a), map(b)) else {
        return f64::INFINITY;
    };
    let from = |pts: &[[f64; 2]], poly: &[[f64; 2]]| {
        let n = poly.len();
        pts.iter()
            .map(|&q| {
                (0..n)
                    .map(|j| segment_distance(poly[j], poly[(j + 1) % n], q))
                    .fold(f64::INFINITY, f64::min)
            })
            .fold(0.0, f64::max)
    };
    from(&pa, &pb).max(from(&pb, &pa))
}

/// Image positions of the model contour samples of `prep` under `h` that no
/// edge supports.
pub(super) fn unseen_samples(
    h: &Homography,
    prep: &Prepared,
    omap: &OrientationMap,
) -> Vec<[f64; 2]> {
    let mut out = Vec::new();
    for s in &prep.samples {
        let (Some(a), Some(b)) = (
            h.apply_xy(s.p),
            h.apply_xy([s.p[0] + s.t[0], s.p[1] + s.t[1]]),
        ) else {
            continue;
        };
        let normal = fast_atan2(b[1] - a[1], b[0] - a[0]) + std::f64::consts::FRAC_PI_2;
        if !omap.support(a[0], a[1], orientation_bin(normal), None) {
            out.push(a);
        }
    }
    out
}

/// Whether the image shows part `prep` under `h` ending earlier than the
/// model at one of its ends ([`shorter_end_inside`]); `occluded(q)`: image
/// point `q` lies under another part found whole.
pub(super) fn shorter_part(
    h: &Homography,
    prep: &Prepared,
    omap: &OrientationMap,
    image: Option<&RgbImage>,
    occluded: &dyn Fn([f64; 2]) -> bool,
) -> bool {
    let proj = projector(h.matrix());
    let at = |p: [f64; 2], t: [f64; 2]| -> Option<([f64; 2], u8)> {
        let a = proj(p)?;
        let b = proj([p[0] + t[0], p[1] + t[1]])?;
        let normal = fast_atan2(b[1] - a[1], b[0] - a[0]) + std::f64::consts::FRAC_PI_2;
        Some((a, orientation_bin(normal)))
    };
    let supported_at = |p: [f64; 2], t: [f64; 2]| {
        at(p, t).is_some_and(|(a, bin)| omap.support(a[0], a[1], bin, None))
    };
    // the shifted end contour crosses the part nearly square, so an
    // occluder's boundary supporting it crosses the sides steeply too
    let crossing_at = |p: [f64; 2], t: [f64; 2]| {
        at(p, t).is_some_and(|(a, bin)| omap.crossing_steep(a[0], a[1], bin))
    };
    let hit: Vec<bool> = prep
        .samples
        .iter()
        .map(|s| supported_at(s.p, s.t))
        .collect();
    prep.ends.iter().any(|e| {
        shorter_end_inside(
            e,
            prep,
            &hit,
            &supported_at,
            &crossing_at,
            &proj,
            image,
            occluded,
        )
    })
}

/// Whether, at end `e`, the image shows the part ending *earlier*: the
/// predicted end contour is not seen, but the same contour shifted inward
/// along the line is (at least [`SHIFTED_END_SUPPORTED`] of it), it is no
/// occluder's edge — one crossing the part continues beyond both its sides,
/// or beyond one side when just past the shifted end lies another part found
/// whole (`occluded`) — and the model's holes between there and the
/// predicted end are mostly unsupported, and the face's material (measured
/// on the face kept, `image`) shows on less than [`FACE_RUNS_ON`] of the
/// face beyond. That is a shorter part's end
/// (a 5-hole slat taken for a 7-hole one whose rest lies off the image or
/// in a plain region), not an occlusion. `supported_at(p, t)`: an edge at
/// model point `p` agreeing with tangent `t`; `crossing_at(p, t)`: an edge
/// there crossing `t` at 45° or more (texture running roughly along the
/// part — wood grain — is no occluder's boundary).
#[allow(clippy::too_many_arguments)]
pub(super) fn shorter_end_inside(
    e: &EndCheck,
    prep: &Prepared,
    sample_hit: &[bool],
    supported_at: &dyn Fn([f64; 2], [f64; 2]) -> bool,
    crossing_at: &dyn Fn([f64; 2], [f64; 2]) -> bool,
    at_image: &dyn Fn([f64; 2]) -> Option<[f64; 2]>,
    image: Option<&RgbImage>,
    occluded: &dyn Fn([f64; 2]) -> bool,
) -> bool {
    if e.end.len() < 3 {
        return false;
    }
    let frac = |k: usize, n: usize| k as f64 / n.max(1) as f64;
    // the end is seen where predicted: nothing to explain
    let seen = e.end.iter().filter(|&&k| sample_hit[k]).count();
    if frac(seen, e.end.len()) >= END_CONTOUR_UNSUPPORTED {
        return false;
    }
    // the end contour's extent across the line (its two extreme samples)
    if !e.of_elongated_part() {
        return false;
    }
    let ((lo, hi), width) = (e.across, e.width());
    // the crosswise direction (unit, from `lo` to `hi`)
    let cross = [e.out[1], -e.out[0]];
    let along_in = |p: [f64; 2]| -((p[0] - e.at[0]) * e.out[0] + (p[1] - e.at[1]) * e.out[1]);
    let mut d = 2.0 * SAMPLE_STEP + 0.1 * e.length;
    while d <= MAX_END_SHIFT * e.length {
        let shift = [-d * e.out[0], -d * e.out[1]];
        let at = |p: [f64; 2]| [p[0] + shift[0], p[1] + shift[1]];
        let hits = e
            .end
            .iter()
            .filter(|&&k| {
                let s = &prep.samples[k];
                supported_at(at(s.p), s.t)
            })
            .count();
        if frac(hits, e.end.len()) >= SHIFTED_END_SUPPORTED {
            // does the edge continue outside the part? an occluder's edge
            // crossing it shows just beyond either side, near where the
            // shifted end lies (any edge not parallel to the part's sides)
            let mid = at([
                e.at[0] + 0.5 * (lo + hi) * cross[0],
                e.at[1] + 0.5 * (lo + hi) * cross[1],
            ]);
            let outside = |sign: f64| {
                let radii = [3.0, 6.0, 9.0];
                radii
                    .iter()
                    .filter(|&&r| {
                        let r = 0.5 * width + r;
                        [-6.0, -3.0, 0.0, 3.0, 6.0].iter().any(|&a: &f64| {
                            crossing_at(
                                [
                                    mid[0] + sign * r * cross[0] + a * e.out[0],
                                    mid[1] + sign * r * cross[1] + a * e.out[1],
                                ],
                                e.out,
                            )
                        })
                    })
                    .count()
                    >= 2
            };
            // an occluder lying over the part crosses it: its edge shows
            // beyond both sides, or beyond one (its corner over the part)
            // when the shifted end is the boundary of a part found whole; an
            // edge beyond one side only with nothing found whole past the
            // end is more likely a part's boundary running under this one
            // near its real end
            let (plus, minus) = (outside(1.0), outside(-1.0));
            let under_whole = || {
                [3.0, 6.0].iter().any(|&a: &f64| {
                    at_image([mid[0] + a * e.out[0], mid[1] + a * e.out[1]]).is_some_and(occluded)
                })
            };
            let occluder_edge = (plus && minus) || ((plus || minus) && under_whole());
            if !occluder_edge {
                // the model's conic samples (holes) between the shifted and
                // the predicted end: a longer part visible there shows them
                let (mut n, mut k) = (0usize, 0usize);
                let conics = prep.samples.iter().zip(sample_hit).skip(prep.line_samples);
                for (s, &hit) in conics {
                    let a = along_in(s.p);
                    if a >= 0.0 && a < d - 2.0 * SAMPLE_STEP {
                        n += 1;
                        k += usize::from(hit);
                    }
                }
                // and the face there is not under another part found whole
                // (a fully seen part lying over it explains the missing rest)
                let (mut probes, mut covered) = (0usize, 0usize);
                for &p in &prep.interior {
                    let a = along_in(p);
                    if a >= 0.0 && a < d - 2.0 * SAMPLE_STEP {
                        if let Some(q) = at_image(p) {
                            probes += 1;
                            covered += usize::from(occluded(q));
                        }
                    }
                }
                let explained = covered as f64 > OCCLUDED_FACE * probes as f64;
                // nor does the face's material show on past the shifted end
                // (the part running on under an occluder crossing it; a
                // side's edge would not do: wood grain runs along parts)
                let face_runs_on = || {
                    image.is_some_and(|img| {
                        let in_view = |q: &[f64; 2]| in_image(img, *q);
                        let (mut kept, mut beyond) = (Vec::new(), Vec::new());
                        for &p in &prep.interior {
                            let a = along_in(p);
                            let Some(q) = at_image(p).filter(in_view) else {
                                continue;
                            };
                            if a >= 0.0 && a < d - 2.0 * SAMPLE_STEP {
                                beyond.push(q);
                            } else if a > d + 2.0 * SAMPLE_STEP {
                                kept.push(q);
                            }
                        }
                        let Some(face) = (kept.len() >= MIN_FACE_PROBES)
                            .then(|| colour::measure(img, &kept))
                            .flatten()
                        else {
                            return false;
                        };
                        let same = count_same_material(img, &face, &beyond);
                        beyond.len() >= MIN_FACE_PROBES
                            && same as f64 >= FACE_RUNS_ON * beyond.len() as f64
                    })
                };
                if frac(k, n) < END_CONTOUR_UNSUPPORTED && !explained && !face_runs_on() {
                    return true;
                }
            }
        }
        d += SAMPLE_STEP;
    }
    false
}
