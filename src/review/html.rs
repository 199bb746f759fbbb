//! The page's HTML pieces that every section shares: escaping, the stylesheet (inline, printable,
//! no font fetched: the reader's own sans-serif), PNG data: URIs, and the page's frame.

use base64::Engine as _;

/// `s` with the five characters that HTML gives a meaning escaped (text and attribute values).
pub fn esc(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&#39;"),
            c => o.push(c),
        }
    }
    o
}

/// A PNG of `img` as a `data:` URI.
pub fn png_uri(img: &image::RgbImage) -> Result<String, image::ImageError> {
    let mut bytes = Vec::new();
    img.write_to(
        &mut std::io::Cursor::new(&mut bytes),
        image::ImageFormat::Png,
    )?;
    Ok(format!(
        "data:image/png;base64,{}",
        base64::engine::general_purpose::STANDARD.encode(&bytes)
    ))
}

/// An optional number with `digits` decimals, or a dash.
pub fn num(v: Option<f64>, digits: usize) -> String {
    v.map_or("–".into(), |v| format!("{v:.digits$}"))
}

/// A share as a percentage with one decimal.
pub fn pct(n: u64, of: u64) -> String {
    if of == 0 {
        "–".into()
    } else {
        format!("{:.1}%", 100.0 * n as f64 / of as f64)
    }
}

const STYLE: &str = "
body{font-family:system-ui,-apple-system,'Segoe UI',Roboto,'DejaVu Sans',sans-serif;color:#1a1a1a;
 max-width:1100px;margin:0 auto;padding:16px 24px;line-height:1.45;background:#fff}
h1{font-size:1.6em;margin:.2em 0}h2{font-size:1.25em;margin-top:1.6em;border-bottom:2px solid #ddd;
 padding-bottom:.2em}h3{font-size:1.05em;margin:1em 0 .3em}
.verdict{border-radius:8px;padding:14px 18px;margin:12px 0;border:3px solid}
.verdict .big{font-size:1.7em;font-weight:700}
.pass{background:#e9f7ec;border-color:#2e8b45}.pass .big{color:#1e6b32}
.fail{background:#fdecea;border-color:#c62828}.fail .big{color:#b71c1c}
.warning{background:#fff3cd;border:3px solid #b8860b;border-radius:8px;padding:12px 16px;
 font-weight:700;font-size:1.15em;margin:10px 0}
table{border-collapse:collapse;margin:.5em 0;width:100%}
th,td{border:1px solid #ccc;padding:4px 8px;text-align:left;vertical-align:top}
th{background:#f3f3f3}td.n{text-align:right;font-variant-numeric:tabular-nums}
code,.hash{font-family:ui-monospace,'DejaVu Sans Mono',monospace;font-size:.88em;word-break:break-all}
.muted{color:#555}.bad{color:#b71c1c;font-weight:700}.ok{color:#1e6b32;font-weight:700}
.strip{width:100%;height:auto;display:block;margin:2px 0 6px}
.legend span{display:inline-block;margin-right:14px}.sw{display:inline-block;width:14px;height:10px;
 margin-right:4px;border:1px solid #999;vertical-align:middle}
.tiles{display:flex;flex-wrap:wrap;gap:10px}.tile{width:172px;font-size:.85em}
.tile img{width:164px;height:164px;border:4px solid #2e8b45;image-rendering:auto;display:block}
.tile.badtile img{border-color:#c62828}.tile.heldtile img{border-color:#d4a017}
.pair{display:flex;gap:4px}.pair .tile{width:auto}
.figure svg{width:100%;height:auto}
th.sort{cursor:pointer}
code.flag{display:inline-block;background:#f3f3f3;border:1px solid #ddd;border-radius:3px;
 padding:0 4px;margin:1px 0;white-space:nowrap}
@media print{body{max-width:none;padding:0}h2{break-after:avoid}.tile,.figure,table{break-inside:avoid}}
";

/// The whole page around `body`, titled `title`; `script` (may be empty) goes inline at the end.
pub fn page(title: &str, body: &str, script: &str) -> String {
    let script = if script.is_empty() {
        String::new()
    } else {
        format!("<script>{script}</script>\n")
    };
    format!(
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n\
         <meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n\
         <title>{}</title>\n<style>{STYLE}</style>\n</head>\n<body>\n{body}\n{script}</body>\n</html>\n",
        esc(title)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn escaping_leaves_no_markup_and_a_png_uri_decodes_back() {
        assert_eq!(
            esc("<a href=\"x\">&'"),
            "&lt;a href=&quot;x&quot;&gt;&amp;&#39;"
        );
        let img = image::RgbImage::from_fn(3, 2, |x, y| image::Rgb([x as u8 * 80, y as u8, 7]));
        let uri = png_uri(&img).unwrap();
        let b64 = uri.strip_prefix("data:image/png;base64,").unwrap();
        let bytes = base64::engine::general_purpose::STANDARD
            .decode(b64)
            .unwrap();
        let back = image::load_from_memory(&bytes).unwrap().to_rgb8();
        assert_eq!(back, img);
    }
}
