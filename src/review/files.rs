//! The files the page is about, so that a reviewer can confirm that the video they received is the
//! one audited: name, size, duration, frame size and SHA-256 of the original and of the output.

use std::path::Path;

use super::html::esc;

/// What the page says about one file.
#[derive(Debug, Clone)]
pub struct FileFacts {
    /// As it was named to fat.
    pub path: String,
    pub size: Option<u64>,
    /// SHA-256 in hex (`None`: not a readable file, e.g. a URL).
    pub sha256: Option<String>,
    pub duration_s: Option<f64>,
    pub frames: Option<u64>,
    pub width: usize,
    pub height: usize,
}

impl FileFacts {
    /// Reads the file's size and digest, and asks FFmpeg for its duration and frame size (what
    /// FFmpeg cannot open keeps them empty).
    pub fn of(path: &str) -> FileFacts {
        let meta = std::fs::metadata(path).ok().filter(|m| m.is_file());
        let sha256 = meta.as_ref().and_then(|m| {
            let mtime = m
                .modified()
                .ok()
                .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
                .map_or(0, |d| d.as_nanos() as i64);
            crate::batch::digest::file(Path::new(path), m.len(), mtime)
        });
        let info = crate::video::Decoder::open(path, None)
            .ok()
            .map(|d| d.info().clone());
        FileFacts {
            path: path.to_string(),
            size: meta.map(|m| m.len()),
            sha256,
            duration_s: info.as_ref().and_then(|i| i.duration_s),
            frames: info.as_ref().and_then(|i| i.frames),
            width: info.as_ref().map_or(0, |i| i.width),
            height: info.as_ref().map_or(0, |i| i.height),
        }
    }

    /// The file's name without its folder.
    pub fn name(&self) -> String {
        Path::new(&self.path)
            .file_name()
            .map_or(self.path.clone(), |n| n.to_string_lossy().into_owned())
    }

    /// One row of the files table, headed `role`.
    pub fn row(&self, role: &str) -> String {
        let size = self.size.map_or("–".into(), human_size);
        let duration = match (self.duration_s, self.frames) {
            (Some(d), Some(f)) => format!("{d:.2} s ({f} frames)"),
            (Some(d), None) => format!("{d:.2} s"),
            (None, Some(f)) => format!("{f} frames"),
            (None, None) => "–".into(),
        };
        format!(
            "<tr><th>{}</th><td><b>{}</b><br><span class=\"muted\">{}</span></td><td class=\"n\">{}</td>\
             <td>{duration}<br>{}×{}</td><td class=\"hash\">{}</td></tr>\n",
            esc(role),
            esc(&self.name()),
            esc(&self.path),
            esc(&size),
            self.width,
            self.height,
            esc(self.sha256.as_deref().unwrap_or("(not a file: no digest)"))
        )
    }
}

/// Bytes in the unit a reader expects (1 kB = 1000 bytes), with the exact count.
pub fn human_size(n: u64) -> String {
    let units = ["bytes", "kB", "MB", "GB", "TB"];
    let mut v = n as f64;
    let mut u = 0;
    while v >= 1000.0 && u + 1 < units.len() {
        v /= 1000.0;
        u += 1;
    }
    if u == 0 {
        format!("{n} bytes")
    } else {
        format!("{v:.1} {} ({n} bytes)", units[u])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_has_its_size_and_sha256() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a.bin");
        std::fs::write(&p, b"abc").unwrap();
        let f = FileFacts::of(p.to_str().unwrap());
        assert_eq!(f.size, Some(3));
        assert_eq!(
            f.sha256.as_deref(),
            Some("ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad")
        );
        assert_eq!(f.name(), "a.bin");
        assert!(f.row("Output").contains("ba7816bf"));
        assert_eq!(human_size(999), "999 bytes");
        assert_eq!(human_size(1_234_567), "1.2 MB (1234567 bytes)");
    }
}
