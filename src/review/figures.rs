//! The expression figures: one face's four action curves over time, the original's against the
//! output's, drawn by `plotters` as SVG (vector, so they print sharp; text as SVG `<text>` in the
//! reader's sans-serif, no font file), and the sentence that says how to read them.

use plotters::prelude::*;

use crate::audit::motion::{self, ACTION_NAMES};
use crate::audit::plot::Curves;

const ORIGINAL: RGBColor = RGBColor(40, 90, 200);
const OUTPUT: RGBColor = RGBColor(230, 110, 20);

/// What each action is, for a reader who is not an engineer.
pub const ACTION_WORDS: [&str; 4] = [
    "mouth opening",
    "mouth width (smiling)",
    "eyebrow raise",
    "eye opening",
];

/// The figures' legend (HTML, above them: a legend inside a panel hides its curves).
pub fn legend() -> String {
    let sw = |c: RGBColor| format!("background:rgb({},{},{})", c.0, c.1, c.2);
    format!(
        "<p class=\"legend\"><span><i class=\"sw\" style=\"{}\"></i>original (the person)</span>\
         <span><i class=\"sw\" style=\"{}\"></i>output (the replacement face)</span></p>",
        sw(ORIGINAL),
        sw(OUTPUT)
    )
}

/// How to read the figures.
pub const HOW_TO_READ: &str = "Each panel follows one movement of the face over time, measured \
    from its landmarks in units of the distance between the eyes. The blue line is the person in \
    the original video, the orange line the face that replaces them in the output. Where the two \
    lines rise and fall together, the output keeps the person's expressions: r (correlation) near 1 \
    means they move together, gain near 1 means by as much. These figures say how expressive the \
    output is; they say nothing about whether the person can be recognized (that is the verdict \
    above).";

/// The four panels of `c` as an SVG document, `width` wide.
pub fn actions_svg(c: &Curves, width: u32) -> Result<String, String> {
    let mut svg = String::new();
    let panel = 170;
    {
        let root = SVGBackend::with_string(&mut svg, (width, 4 * panel)).into_drawing_area();
        root.fill(&WHITE).map_err(|e| e.to_string())?;
        let (t0, t1) = c
            .time
            .iter()
            .fold((f64::MAX, f64::MIN), |(a, b), &t| (a.min(t), b.max(t)));
        let t1 = if t1 > t0 { t1 } else { t0 + 1.0 };
        for (k, area) in root.split_evenly((4, 1)).iter().enumerate() {
            let a: Vec<f64> = c.original.iter().map(|v| v[k]).collect();
            let b: Vec<f64> = c.output.iter().map(|v| v[k]).collect();
            let lo = a.iter().chain(&b).copied().fold(f64::MAX, f64::min);
            let hi = a.iter().chain(&b).copied().fold(f64::MIN, f64::max);
            let pad = ((hi - lo) * 0.08).max(0.02);
            let caption = format!(
                "{} ({}): r {}, gain {}",
                ACTION_WORDS[k],
                ACTION_NAMES[k],
                fmt(motion::pearson(&a, &b)),
                fmt(motion::gain(&a, &b))
            );
            let mut chart = ChartBuilder::on(area)
                .caption(caption, ("sans-serif", 17))
                .margin(6)
                .x_label_area_size(if k == 3 { 30 } else { 18 })
                .y_label_area_size(50)
                .build_cartesian_2d(t0..t1, (lo - pad)..(hi + pad))
                .map_err(|e| e.to_string())?;
            let mut mesh = chart.configure_mesh();
            mesh.y_labels(4)
                .x_labels(8)
                .light_line_style(WHITE.mix(0.0))
                .label_style(("sans-serif", 14));
            if k == 3 {
                mesh.x_desc("time (s)");
            }
            mesh.draw().map_err(|e| e.to_string())?;
            for (series, colour) in [(&a, ORIGINAL), (&b, OUTPUT)] {
                let points = c.time.iter().copied().zip(series.iter().copied());
                chart
                    .draw_series(LineSeries::new(points, colour.stroke_width(2)))
                    .map_err(|e| e.to_string())?;
            }
        }
        root.present().map_err(|e| e.to_string())?;
    }
    Ok(svg)
}

fn fmt(v: Option<f64>) -> String {
    v.map_or("–".into(), |v| format!("{v:.2}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_svg_holds_both_curves_of_each_panel_and_no_external_reference() {
        let n = 30;
        let c = Curves {
            id: 0,
            time: (0..n).map(|i| i as f64 / 10.0).collect(),
            original: (0..n)
                .map(|i| [0.1, 0.2, 0.3, 0.4].map(|o| o + 0.05 * (i as f64 * 0.5).sin()))
                .collect(),
            output: (0..n)
                .map(|i| [0.1, 0.2, 0.3, 0.4].map(|o| o + 0.04 * (i as f64 * 0.5).sin()))
                .collect(),
        };
        let svg = actions_svg(&c, 900).unwrap();
        assert!(svg.starts_with("<svg"), "{}", &svg[..60]);
        // Two polylines a panel, each with a point per sample.
        let lines: Vec<&str> = svg.split("<polyline").skip(1).collect();
        assert!(lines.len() >= 8, "{} polylines", lines.len());
        for w in ACTION_WORDS {
            assert!(svg.contains(w), "no caption {w}");
        }
        assert!(svg.contains("r 1.00"), "identical shapes correlate 1");
        assert!(
            !svg.contains("href"),
            "an SVG that refers to nothing outside"
        );
    }
}
