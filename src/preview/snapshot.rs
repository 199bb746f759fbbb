//! The snapshots `s` saves: a PNG of what is on screen, named by the UTC time.
//!
//! The calendar is H. Hinnant's 15-line `civil_from_days` rather than the `time` or `chrono` crate:
//! a file name (and a batch run's UTC stamp, `src/batch/runs.rs`) is all fat needs of dates.

use image::ImageEncoder;

/// Encodes a 0RGB buffer as an RGB PNG.
pub(super) fn encode_png(buf: &[u32], w: usize, h: usize) -> Result<Vec<u8>, String> {
    let rgb: Vec<u8> = buf
        .iter()
        .flat_map(|p| [(p >> 16) as u8, (p >> 8) as u8, *p as u8])
        .collect();
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(&rgb, w as u32, h as u32, image::ExtendedColorType::Rgb8)
        .map_err(|e| e.to_string())?;
    Ok(png)
}

/// `fat-preview-YYYYMMDD-HHMMSSZ-N.png` for a UTC time in seconds since the Unix epoch.
pub(super) fn snapshot_name(unix_secs: i64, n: u32) -> String {
    let (days, secs) = (unix_secs.div_euclid(86_400), unix_secs.rem_euclid(86_400));
    let (y, m, d) = civil_from_days(days);
    format!(
        "fat-preview-{y:04}{m:02}{d:02}-{:02}{:02}{:02}Z-{n}.png",
        secs / 3600,
        secs / 60 % 60,
        secs % 60
    )
}

/// The proleptic Gregorian date of a day count from 1970-01-01 (H. Hinnant's `civil_from_days`).
pub(crate) fn civil_from_days(days: i64) -> (i64, u32, u32) {
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}
