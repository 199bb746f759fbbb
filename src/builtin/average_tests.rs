use super::*;

/// The reference face in 68 points, 1 unit wide around the origin.
fn shape() -> Vec<Point> {
    crate::landmarks::to_ibug68(&crate::geometry::reference::neutral_66())
}

/// A smooth colour pattern (bilinear resampling changes it by well under a grey level).
fn pattern(w: u32, h: u32) -> RgbImage {
    RgbImage::from_fn(w, h, |x, y| {
        let (x, y) = (x as f64, y as f64);
        image::Rgb([
            (128.0 + 60.0 * (x / 9.0).sin() * (y / 11.0).cos()).round() as u8,
            (100.0 + 40.0 * ((x + y) / 13.0).sin()).round() as u8,
            (90.0 + 0.5 * x + 0.3 * y).round() as u8,
        ])
    })
}

fn similarity(deg: f64, scale: f64, tx: f64, ty: f64) -> Similarity {
    let r = deg.to_radians();
    Similarity {
        a: scale * r.cos(),
        b: scale * r.sin(),
        tx,
        ty,
    }
}

/// `photo` resampled through `t` (the output at q is the photo at t⁻¹(q)), `w × h`.
fn moved(photo: &RgbImage, t: &Similarity, w: u32, h: u32) -> RgbImage {
    let back = t.inverse();
    RgbImage::from_fn(w, h, |x, y| {
        let p = back.apply([x as f64, y as f64]);
        let c = sample(photo, p[0], p[1]);
        image::Rgb(c.map(|v| v.round() as u8))
    })
}

fn max_diff_inside(a: &RgbImage, b: &RgbImage, inside: impl Fn(u32, u32) -> bool) -> u8 {
    let mut worst = 0;
    for (x, y, p) in a.enumerate_pixels() {
        if inside(x, y) {
            let q = b.get_pixel(x, y);
            for c in 0..3 {
                worst = worst.max(p[c].abs_diff(q[c]));
            }
        }
    }
    worst
}

fn frame() -> Frame {
    Frame::around(30.0, 4.0)
}

/// The reference shape placed in `frame()`.
fn placed() -> Vec<Point> {
    let f = frame();
    let s = shape();
    f.placement(&s).unwrap().apply_all(&s)
}

#[test]
fn warping_a_photo_onto_its_own_landmarks_is_the_identity() {
    let photo = pattern(130, 110);
    let s = similarity(0.0, 90.0, 65.0, 50.0).apply_all(&shape());
    let f = Frame {
        width: 130,
        height: 110,
        center: [0.0, 0.0],
        scale: 1.0,
    };
    let mut pts = s.clone();
    pts.extend(f.border());
    let tris = triangulate(&pts).unwrap();
    let mut sum = vec![0.0; 3 * 130 * 110];
    let drawn = warp_add(&photo, &pts, &pts, &tris, (130, 110), &mut sum);
    assert_eq!(drawn, 130 * 110, "every pixel once");
    let out = RgbImage::from_raw(130, 110, sum.iter().map(|v| v.round() as u8).collect()).unwrap();
    assert_eq!(max_diff_inside(&out, &photo, |_, _| true), 0);
}

#[test]
fn the_mean_of_similarity_copies_is_the_shape() {
    let f = frame();
    let s = shape();
    let copies: Vec<Vec<Point>> = [
        similarity(0.0, 100.0, 300.0, 200.0),
        similarity(12.0, 80.0, 50.0, 70.0),
        similarity(-20.0, 140.0, 400.0, 90.0),
    ]
    .iter()
    .map(|t| t.apply_all(&s))
    .collect();
    let refs: Vec<&[Point]> = copies.iter().map(|c| c.as_slice()).collect();
    let (mean, fits) = mean_shape(&refs, &f).unwrap();
    let want = placed();
    for (m, w) in mean.iter().zip(&want) {
        assert!(
            (m[0] - w[0]).abs() < 1e-9 && (m[1] - w[1]).abs() < 1e-9,
            "{m:?} vs {w:?}"
        );
    }
    // Each fit takes its copy onto the mean.
    for (c, t) in copies.iter().zip(&fits) {
        let back = t.apply_all(c);
        assert!(back
            .iter()
            .zip(&want)
            .all(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]) < 1e-9));
    }
    // The placed mean (smiles onto a neutral): copies placed on the stable points give the shape.
    let (placed_mean, _) = placed_mean(&refs, &want, Some(crate::geometry::STABLE_POINTS)).unwrap();
    assert!(placed_mean
        .iter()
        .zip(&want)
        .all(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]) < 1e-9));
    // The mean is in the frame: centroid at the centre, the eyes level, the size as asked.
    let c = centroid(&mean);
    assert!((c[0] - f.center[0]).abs() < 1e-9 && (c[1] - f.center[1]).abs() < 1e-9);
    assert!((face_scale(&mean) - f.scale).abs() < 1e-9);
    assert!((centroid(&mean[36..42])[1] - centroid(&mean[42..48])[1]).abs() < 1e-9);
}

#[test]
fn averaging_copies_of_one_photo_gives_the_photo_back() {
    let f = frame();
    let (w, h) = (f.width, f.height);
    let photo = pattern(w, h);
    let pts = placed();
    // Identical copies: exactly the photo.
    let faces = vec![
        Face {
            photo: &photo,
            points: &pts
        };
        3
    ];
    let avg = average(&faces, &f, None).unwrap();
    assert_eq!(max_diff_inside(&avg.image, &photo, |_, _| true), 0);
    // Copies moved, turned and scaled (each resampled once): the photo again inside the face.
    let moves = [
        similarity(10.0, 1.3, 20.0, -10.0),
        similarity(-7.0, 0.8, 30.0, 35.0),
        similarity(0.0, 1.1, 5.0, 8.0),
    ];
    let photos: Vec<RgbImage> = moves.iter().map(|t| moved(&photo, t, 200, 200)).collect();
    let shapes: Vec<Vec<Point>> = moves.iter().map(|t| t.apply_all(&pts)).collect();
    let faces: Vec<Face> = photos
        .iter()
        .zip(&shapes)
        .map(|(p, s)| Face {
            photo: p,
            points: s,
        })
        .collect();
    let avg = average(&faces, &f, None).unwrap();
    let face = crate::geometry::BBox::of(&pts).unwrap();
    let inside = |x: u32, y: u32| {
        let (x, y) = (x as f64, y as f64);
        x > face.x0 && x < face.x1 && y > face.y0 && y < face.y1
    };
    let worst = max_diff_inside(&avg.image, &photo, inside);
    assert!(worst <= 2, "{worst} grey levels off inside the face");
    assert!(avg
        .points
        .iter()
        .zip(&pts)
        .all(|(p, q)| (p[0] - q[0]).hypot(p[1] - q[1]) < 1e-6));
}

#[test]
fn the_average_of_two_colours_is_their_mean() {
    let f = frame();
    let pts = placed();
    let dark = RgbImage::from_pixel(f.width, f.height, image::Rgb([100, 20, 0]));
    let light = RgbImage::from_pixel(f.width, f.height, image::Rgb([200, 60, 255]));
    let other = similarity(5.0, 1.05, 3.0, -2.0).apply_all(&pts);
    let faces = [
        Face {
            photo: &dark,
            points: &pts,
        },
        Face {
            photo: &light,
            points: &other,
        },
    ];
    let avg = average(&faces, &f, None).unwrap();
    assert!(
        avg.image.pixels().all(|p| p.0 == [150, 40, 128]),
        "{:?}",
        avg.image.get_pixel(0, 0)
    );
}

#[test]
fn bad_faces_are_errors_not_panics() {
    let f = frame();
    let photo = pattern(10, 10);
    assert!(average(&[], &f, None).is_err());
    let short = vec![[0.0, 0.0]; 66];
    assert!(average(
        &[Face {
            photo: &photo,
            points: &short
        }],
        &f,
        None
    )
    .is_err());
    let flat = vec![[3.0, 3.0]; 68];
    assert!(average(
        &[Face {
            photo: &photo,
            points: &flat
        }],
        &f,
        None
    )
    .is_err());
    let nan = vec![[f64::NAN, 1.0]; 68];
    assert!(average(
        &[Face {
            photo: &photo,
            points: &nan
        }],
        &f,
        None
    )
    .is_err());
    assert!(f.placement(&nan).is_none());
}
