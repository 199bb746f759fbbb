//! The consistency checks of a target file's contents. The framing (magic, version, CRC) only says
//! that the bytes are the ones written; these say that what they hold fits together, so that a file
//! written by a buggy or foreign tool is refused on load, naming what disagrees, instead of failing
//! (or silently drawing no appearance change) in the middle of a video.

use crate::appearance::Template;
use crate::{Point, N_POINTS};

use super::{ModelKind, Target};

/// The template sizes a target may have (pixels across the face).
const TEMPLATE_SIZES: std::ops::RangeInclusive<usize> = 16..=1024;
/// The smallest photo a target may hold.
const MIN_PHOTO: u32 = 8;

impl Target {
    /// Checks that the parts of a parsed target agree with each other: the shapes have 66 finite
    /// points, the neutral lies on the photo, the mesh fits the points, the template can be built,
    /// and every predictor maps 66 points' shape change onto that template's pixels with finite
    /// values. The message names the part and both sizes.
    pub(super) fn validate(&self) -> Result<(), String> {
        let (w, h) = (self.photo.width(), self.photo.height());
        if w < MIN_PHOTO || h < MIN_PHOTO {
            return Err(format!(
                "the photo is {w}x{h} px, expected at least {MIN_PHOTO}x{MIN_PHOTO}"
            ));
        }
        points("the neutral", &self.neutral)?;
        points("the template shape", &self.template_shape)?;
        // Landmarks are pixel centres: -0.5 and w - 0.5 are the photo's edges (a pixel of slack).
        let (fw, fh) = (f64::from(w), f64::from(h));
        if let Some((i, p)) = self
            .neutral
            .iter()
            .enumerate()
            .find(|(_, p)| !(-1.0..=fw).contains(&p[0]) || !(-1.0..=fh).contains(&p[1]))
        {
            return Err(format!(
                "neutral point {i} ({:.1}, {:.1}) lies outside the {w}x{h} photo",
                p[0], p[1]
            ));
        }
        self.mesh.check(N_POINTS).map_err(|e| e.to_string())?;
        if !TEMPLATE_SIZES.contains(&self.template_size) {
            return Err(format!(
                "template size {} px, expected {}..={}",
                self.template_size,
                TEMPLATE_SIZES.start(),
                TEMPLATE_SIZES.end()
            ));
        }
        let template = Template::new(&self.template_shape, &self.mesh, self.template_size)
            .map_err(|e| format!("the template cannot be built: {e}"))?;
        if self.predictors.is_empty() {
            return Err("no predictor (a target has at least the direct warp)".into());
        }
        for (i, (kind, p)) in self.predictors.iter().enumerate() {
            if self.predictors[..i].iter().any(|(k, _)| k == kind) {
                return Err(format!("two {kind:?} predictors"));
            }
            p.check_fits(template.d(), 2 * N_POINTS)
                .map_err(|e| format!("the {kind:?} {e}"))?;
            if p.d != template.d() {
                // A direct warp predicts nothing, but its file entry still names the template's d.
                return Err(format!(
                    "the {kind:?} predictor is for {} pixels but the template has {}",
                    p.d,
                    template.d()
                ));
            }
            if let Some(x) = p.b.iter().chain(&p.a).find(|x| !x.is_finite()) {
                return Err(format!("the {kind:?} predictor holds {x} (not finite)"));
            }
            if *kind == ModelKind::Direct && !p.is_zero() {
                return Err(format!(
                    "the Direct predictor has rank {}, expected 0 (no appearance change)",
                    p.k
                ));
            }
        }
        Ok(())
    }
}

/// 66 finite points.
fn points(what: &str, shape: &[Point]) -> Result<(), String> {
    if shape.len() != N_POINTS {
        return Err(format!(
            "{what} has {} points, expected {N_POINTS}",
            shape.len()
        ));
    }
    if let Some(i) = shape
        .iter()
        .position(|p| !p[0].is_finite() || !p[1].is_finite())
    {
        return Err(format!("{what}'s point {i} is not finite"));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    //! Each test writes an inconsistent target with the format's own writer (so the framing and its
    //! checksum are right and only the consistency check can catch it) and asserts the message.

    use std::path::Path;

    use super::super::tests::sample;
    use super::super::{ModelKind, Target, TargetError};

    /// Writes `t` through `to_bytes` and returns the message of the load error, checking that it is
    /// an `Invalid` error naming the file.
    fn refused(t: &Target) -> String {
        let bytes = t.to_bytes().expect("the writer does not check");
        let err = Target::from_bytes(&bytes, Path::new("bad.fatt")).unwrap_err();
        assert!(
            matches!(err, TargetError::Invalid { .. }),
            "not a consistency error: {err}"
        );
        let m = err.to_string();
        assert!(m.starts_with("target bad.fatt: "), "{m}");
        m
    }

    #[test]
    fn the_sample_itself_is_consistent() {
        let t = sample();
        let bytes = t.to_bytes().unwrap();
        Target::from_bytes(&bytes, Path::new("good.fatt")).unwrap();
    }

    #[test]
    fn predictor_shape_values_must_match_the_points() {
        let mut t = sample();
        let p = &mut t.predictors[0].1;
        p.v = 136;
        p.a = vec![0.5; 136 * p.k];
        let m = refused(&t);
        assert!(
            m.ends_with(
                "the Personal predictor: maps 136 shape values but the template has 66 points (132 values)"
            ),
            "{m}"
        );
    }

    #[test]
    fn predictor_pixels_must_match_the_template() {
        let mut t = sample();
        let p = &mut t.predictors[0].1;
        let d = p.d;
        p.d = d + 5;
        p.b = vec![0.5; (d + 5) * p.k];
        let m = refused(&t);
        assert!(
            m.ends_with(&format!(
                "the Personal predictor: predicts {} pixels but the template has {d}",
                d + 5
            )),
            "{m}"
        );
        // Also for the direct warp's entry, which predicts nothing.
        let mut t = sample();
        t.predictors[1].1.d += 1;
        let m = refused(&t);
        assert!(m.contains("the Direct predictor is for"), "{m}");
    }

    #[test]
    fn predictor_values_must_be_finite() {
        let mut t = sample();
        t.predictors[0].1.b[7] = f32::NAN;
        assert!(refused(&t).ends_with("the Personal predictor holds NaN (not finite)"));
        let mut t = sample();
        t.predictors[0].1.a[0] = f32::INFINITY;
        assert!(refused(&t).ends_with("the Personal predictor holds inf (not finite)"));
    }

    #[test]
    fn predictors_are_unique_present_and_direct_is_zero() {
        let mut t = sample();
        t.predictors[1].0 = ModelKind::Personal;
        assert!(refused(&t).ends_with("two Personal predictors"));
        let mut t = sample();
        t.predictors.clear();
        assert!(refused(&t).contains("no predictor"));
        let mut t = sample();
        t.predictors[0].0 = ModelKind::Direct;
        t.predictors[1].0 = ModelKind::Generic;
        assert!(refused(&t).contains("the Direct predictor has rank 3, expected 0"));
    }

    #[test]
    fn shapes_have_66_points() {
        let mut t = sample();
        t.template_shape.extend([[1.0, 1.0]; 4]);
        assert!(refused(&t).ends_with("the template shape has 70 points, expected 66"));
        let mut t = sample();
        t.neutral.pop();
        assert!(refused(&t).ends_with("the neutral has 65 points, expected 66"));
    }

    /// JSON cannot hold NaN (the writer turns it into null, which does not parse back), so this
    /// check is exercised on the parsed form directly.
    #[test]
    fn shapes_are_finite() {
        let mut t = sample();
        t.neutral[9][1] = f64::NAN;
        assert_eq!(
            t.validate().unwrap_err(),
            "the neutral's point 9 is not finite"
        );
        let mut t = sample();
        t.template_shape[0][0] = f64::INFINITY;
        assert_eq!(
            t.validate().unwrap_err(),
            "the template shape's point 0 is not finite"
        );
    }

    #[test]
    fn the_neutral_lies_on_the_photo() {
        let mut t = sample();
        t.neutral[3] = [55.0, 4.0];
        assert!(refused(&t).ends_with("neutral point 3 (55.0, 4.0) lies outside the 40x30 photo"));
    }

    #[test]
    fn mesh_fits_the_points() {
        let mut t = sample();
        t.mesh.triangles[1] = [1, 70, 11];
        assert!(refused(&t).ends_with(
            "geometry: mesh triangle 1 [1, 70, 11] refers to point 70, but there are 66"
        ));
        let mut t = sample();
        t.mesh.mouth.push(false);
        assert!(refused(&t).ends_with("geometry: mesh has 2 triangles but 3 mouth flags"));
        let mut t = sample();
        t.mesh.triangles.clear();
        t.mesh.mouth.clear();
        assert!(refused(&t).ends_with("geometry: mesh has no triangles"));
        let mut t = sample();
        t.mesh.triangles[0] = [4, 4, 5];
        assert!(refused(&t).ends_with("geometry: mesh triangle 0 [4, 4, 5] repeats a point"));
    }

    #[test]
    fn template_size_and_shape_build_a_template() {
        let mut t = sample();
        t.template_size = 5000;
        assert!(refused(&t).ends_with("template size 5000 px, expected 16..=1024"));
        let mut t = sample();
        t.template_shape = vec![[3.0, 3.0]; 66];
        let m = refused(&t);
        assert!(
            m.contains("the template cannot be built: template: mean shape has extent 0"),
            "{m}"
        );
    }

    #[test]
    fn the_photo_is_big_enough() {
        let mut t = sample();
        t.photo = image::RgbImage::new(6, 30);
        assert!(refused(&t).ends_with("the photo is 6x30 px, expected at least 8x8"));
    }

    /// The header's predictor sizes are what the blob reader trusts: a header that claims more
    /// values than the file holds is "cut short", not an allocation of what it claims.
    #[test]
    fn huge_claimed_sizes_are_cut_short_not_allocated() {
        let t = sample();
        let bytes = t.to_bytes().unwrap();
        let payload =
            crate::container::unwrap(&bytes, super::super::MAGIC, super::super::VERSION).unwrap();
        let n = u32::from_le_bytes(payload[..4].try_into().unwrap()) as usize;
        let mut header: serde_json::Value = serde_json::from_slice(&payload[4..4 + n]).unwrap();
        header["predictors"][0]["d"] = serde_json::json!(u64::MAX / 8);
        let json = serde_json::to_vec(&header).unwrap();
        let mut p = (json.len() as u32).to_le_bytes().to_vec();
        p.extend_from_slice(&json);
        p.extend_from_slice(&payload[4 + n..]);
        let framed = crate::container::wrap(super::super::MAGIC, super::super::VERSION, &p);
        let err = Target::from_bytes(&framed, Path::new("huge.fatt")).unwrap_err();
        let m = err.to_string();
        assert!(
            m.contains("huge.fatt") && (m.contains("overflows") || m.contains("cut short")),
            "{m}"
        );
    }
}
