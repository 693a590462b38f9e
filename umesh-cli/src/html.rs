//! `report.html`: what a build or an evaluation produced, readable offline
//! in any browser without a script — parameters, a metrics table whose
//! every number is the one in report.json (each cell names its JSON key in
//! `data-key`), the differentiable method's loss curves as inline SVG with
//! the level changes marked, and per evaluation view the original, the
//! micro-mesh, the error heat map and the level map as PNG files in
//! `report-views/` beside it (at most 256² each, so the defaults stay a few
//! MB).

use anyhow::{Context, Result};
use serde_json::Value;
use std::fmt::Write as _;
use std::path::Path;
use umesh_core::glam::Vec3;
use umesh_eval::Evaluation;
use umesh_io::Overwrite;
use umesh_opt::diff::CurvePoint;

/// The folder of the view images, beside report.html.
pub(crate) const VIEWS_DIR: &str = "report-views";

/// Largest side of a view image in the report.
const THUMB: u32 = 256;

/// The error heat map colour of a pixel pair: black → red → yellow → white
/// as the mean absolute RGB difference goes 0 → 0.25 → 0.5 → 0.75.
pub(crate) fn heat(a: Vec3, b: Vec3) -> Vec3 {
    let e = ((a - b).abs().element_sum() / 3.0 * 4.0).clamp(0.0, 1.0) * 3.0;
    Vec3::new(e.min(1.0), (e - 1.0).clamp(0.0, 1.0), (e - 2.0).clamp(0.0, 1.0))
}

/// Level colours (linear RGB), level 0 to 5.
const LEVEL_COLOURS: [[f32; 3]; 6] = [
    [0.05, 0.05, 0.45],
    [0.0, 0.25, 0.7],
    [0.0, 0.55, 0.35],
    [0.6, 0.6, 0.0],
    [0.8, 0.25, 0.0],
    [0.7, 0.0, 0.2],
];

/// The colour of a level; the background ([`umesh_eval::NO_LEVEL`]) is
/// near black.
fn level_colour(l: u8) -> Vec3 {
    LEVEL_COLOURS.get(usize::from(l)).map_or(Vec3::splat(0.02), |c| Vec3::from_array(*c))
}

/// One row of the metrics table: a label and the report.json key path
/// (dot-separated, array indices as numbers) of its value.
pub(crate) struct Metric {
    pub label: &'static str,
    pub key: String,
}

impl Metric {
    pub fn new(label: &'static str, key: impl Into<String>) -> Self {
        Self { label, key: key.into() }
    }
}

/// What a report shows.
pub(crate) struct Report<'a> {
    /// Page title.
    pub title: String,
    /// The whole report.json document (the metrics are looked up in it).
    pub json: &'a Value,
    /// The options shown in the parameters table.
    pub parameters: Option<&'a Value>,
    /// Rows of the metrics table.
    pub metrics: Vec<Metric>,
    /// Loss curves of a differentiable build.
    pub curve: Option<&'a [CurvePoint]>,
    /// The evaluation, if one was run (its per-view PSNR).
    pub evaluation: Option<&'a Evaluation>,
    /// Its view images, as [`write_views`] wrote them.
    pub views: &'a [View],
}

/// One image of a view in `report-views/`.
pub(crate) struct Panel {
    /// `original`, `micro`, `error` or `levels`.
    pub kind: &'static str,
    /// Relative to the report's folder.
    pub path: String,
    /// Width and height in pixels.
    pub side: u32,
}

/// The images of one evaluation view.
pub(crate) struct View {
    /// The view's index in the evaluation.
    pub index: usize,
    /// Its images, in column order.
    pub panels: Vec<Panel>,
}

/// Writes the view images of `e` (rendered at `res`²) into
/// `dir/report-views/`: original, micro-mesh, heat map and, where the
/// evaluation kept one, the level map, each shrunk to at most 256².
pub(crate) fn write_views(
    dir: &Path,
    e: &Evaluation,
    res: u32,
    overwrite: Overwrite,
) -> Result<Vec<View>> {
    let mut views = Vec::new();
    if e.images.is_empty() {
        return Ok(views);
    }
    std::fs::create_dir_all(dir.join(VIEWS_DIR))
        .with_context(|| format!("creating {}", dir.join(VIEWS_DIR).display()))?;
    crate::watch_temporaries(&dir.join(VIEWS_DIR));
    let n = (res * res) as usize;
    let count = e.images.len();
    for (v, (a, b)) in e.images.iter().enumerate() {
        if a.data.len() != n || b.data.len() != n {
            continue;
        }
        let diff: Vec<Vec3> = a.data.iter().zip(&b.data).map(|(x, y)| heat(*x, *y)).collect();
        let stem = crate::eval::view_file(v, count);
        let stem = stem.trim_end_matches(".png");
        let mut images = vec![
            ("original", shrink(&a.data, res)),
            ("micro", shrink(&b.data, res)),
            ("error", shrink(&diff, res)),
        ];
        if let Some(levels) = e.level_maps.get(v).filter(|l| l.len() == n) {
            images.push(("levels", shrink_levels(levels, res)));
        }
        let mut panels = Vec::new();
        for (kind, (side, px)) in images {
            let path = format!("{VIEWS_DIR}/{stem}_{kind}.png");
            umesh_io::write_png(dir.join(&path), side, side, &px, overwrite)?;
            panels.push(Panel { kind, path, side });
        }
        views.push(View { index: v, panels });
    }
    Ok(views)
}

/// Removes `dir/report-views/` left by an earlier report (with `--force`:
/// the new images replace the old ones as a whole).
pub(crate) fn remove_views(dir: &Path) -> Result<()> {
    let old = dir.join(VIEWS_DIR);
    if old.is_dir() {
        std::fs::remove_dir_all(&old)
            .with_context(|| format!("{}: cannot replace the folder", old.display()))?;
    }
    Ok(())
}

/// The value at `key` in `json`.
pub(crate) fn lookup<'a>(json: &'a Value, key: &str) -> Option<&'a Value> {
    key.split('.').try_fold(json, |v, k| match k.parse::<usize>() {
        Ok(i) => v.get(i),
        Err(_) => v.get(k),
    })
}

/// A number as shown in the table: integers whole, others to 4
/// significant digits (the JSON keeps every digit).
pub(crate) fn show(v: &Value) -> String {
    match v {
        Value::Number(n) if n.is_u64() || n.is_i64() => n.to_string(),
        Value::Number(n) => {
            let x = n.as_f64().unwrap_or(f64::NAN);
            if x == 0.0 {
                "0".into()
            } else if (1e-2..1e5).contains(&x.abs()) {
                let digits = (3 - x.abs().log10().floor() as i32).max(0) as usize;
                format!("{x:.digits$}")
            } else {
                format!("{x:.3e}")
            }
        }
        Value::String(s) => s.clone(),
        Value::Null => "–".into(),
        other => other.to_string(),
    }
}

fn escape(s: &str) -> String {
    s.replace('&', "&amp;").replace('<', "&lt;").replace('>', "&gt;").replace('"', "&quot;")
}

/// `(key, value)` rows of a nested JSON object, keys joined with dots.
fn flatten(prefix: &str, v: &Value, out: &mut Vec<(String, String)>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let key = if prefix.is_empty() { k.clone() } else { format!("{prefix}.{k}") };
                flatten(&key, x, out);
            }
        }
        other => out.push((prefix.to_string(), show(other))),
    }
}

/// An inline SVG of one loss series against the iteration, with the
/// iterations where the level changed marked.
fn svg_curve(name: &str, points: &[(u32, f64)], marks: &[(u32, u8)]) -> String {
    let (w, h, pad) = (640.0, 160.0, 36.0);
    let finite: Vec<(u32, f64)> = points.iter().copied().filter(|p| p.1.is_finite()).collect();
    let mut s = format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" role=\"img\" aria-label=\"{name}\">"
    );
    let (Some(first), Some(last)) = (finite.first(), finite.last()) else {
        s.push_str("<text x=\"10\" y=\"20\">no finite values</text></svg>");
        return s;
    };
    let (x0, x1) = (f64::from(first.0), f64::from(last.0.max(first.0 + 1)));
    let lo = finite.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
    let hi = finite.iter().map(|p| p.1).fold(f64::NEG_INFINITY, f64::max);
    let span = if hi > lo { hi - lo } else { 1.0 };
    let px = |x: f64| pad + (x - x0) / (x1 - x0) * (w - 2.0 * pad);
    let py = |y: f64| h - pad - (y - lo) / span * (h - 2.0 * pad);
    let _ = write!(
        s,
        "<rect x=\"{pad}\" y=\"{pad}\" width=\"{}\" height=\"{}\" fill=\"none\" stroke=\"#999\"/>",
        w - 2.0 * pad,
        h - 2.0 * pad
    );
    for &(it, level) in marks {
        let x = px(f64::from(it));
        let _ = write!(
            s,
            "<line x1=\"{x:.1}\" y1=\"{pad}\" x2=\"{x:.1}\" y2=\"{}\" stroke=\"#c60\" stroke-dasharray=\"4 3\"/><text x=\"{:.1}\" y=\"{}\" font-size=\"10\" fill=\"#c60\">level {level}</text>",
            h - pad,
            x + 2.0,
            pad - 4.0
        );
    }
    s.push_str("<polyline fill=\"none\" stroke=\"#036\" stroke-width=\"1.2\" points=\"");
    for &(it, y) in &finite {
        let _ = write!(s, "{:.1},{:.1} ", px(f64::from(it)), py(y));
    }
    s.push_str("\"/>");
    let _ = write!(
        s,
        "<text x=\"{pad}\" y=\"14\" font-size=\"12\">{}</text><text x=\"2\" y=\"{:.1}\" font-size=\"10\">{}</text><text x=\"2\" y=\"{:.1}\" font-size=\"10\">{}</text><text x=\"{pad}\" y=\"{}\" font-size=\"10\">iteration {}</text><text x=\"{:.1}\" y=\"{}\" font-size=\"10\">{}</text></svg>",
        escape(name),
        py(hi) + 3.0,
        show(&Value::from(hi)),
        py(lo) + 3.0,
        show(&Value::from(lo)),
        h - 8.0,
        first.0,
        w - pad - 30.0,
        h - 8.0,
        last.0
    );
    s
}

/// Box-filters `px` (`res × res`) down to at most [`THUMB`] per side.
fn shrink(px: &[Vec3], res: u32) -> (u32, Vec<Vec3>) {
    let f = res.div_ceil(THUMB).max(1);
    let out = res / f;
    let (r, f) = (res as usize, f as usize);
    let o = out as usize;
    let mut v = vec![Vec3::ZERO; o * o];
    for y in 0..o {
        for x in 0..o {
            let mut acc = Vec3::ZERO;
            for dy in 0..f {
                for dx in 0..f {
                    acc += px[(y * f + dy) * r + x * f + dx];
                }
            }
            v[y * o + x] = acc / (f * f) as f32;
        }
    }
    (out, v)
}

/// The level map, shrunk by taking each block's top-left pixel (levels are
/// labels, not colours to average).
fn shrink_levels(levels: &[u8], res: u32) -> (u32, Vec<Vec3>) {
    let f = res.div_ceil(THUMB).max(1) as usize;
    let o = res as usize / f;
    let r = res as usize;
    let v = (0..o * o).map(|i| level_colour(levels[(i / o) * f * r + (i % o) * f])).collect();
    (o as u32, v)
}

/// Writes `dir/report.html`, showing the view images already written.
pub(crate) fn write(dir: &Path, r: &Report<'_>, overwrite: Overwrite) -> Result<()> {
    let mut html = String::new();
    let _ = write!(
        html,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>{t}</title><style>\
         body{{font-family:sans-serif;margin:1.5em;max-width:1200px}}\
         table{{border-collapse:collapse;margin:0.5em 0}}td,th{{border:1px solid #ccc;padding:2px 8px;text-align:left}}\
         td.n{{text-align:right;font-variant-numeric:tabular-nums}}img{{image-rendering:pixelated;display:block}}\
         .views td{{vertical-align:top}}.swatch{{display:inline-block;width:1em;height:1em;vertical-align:middle;margin:0 4px}}\
         </style></head><body>\n<h1>{t}</h1>\n",
        t = escape(&r.title)
    );
    // Metrics.
    html.push_str("<h2 id=\"metrics\">Metrics</h2>\n<table class=\"metrics\"><tr><th>metric</th><th>value</th><th>report.json key</th></tr>\n");
    for m in &r.metrics {
        let Some(v) = lookup(r.json, &m.key) else { continue };
        let _ = writeln!(
            html,
            "<tr><td>{}</td><td class=\"n\" data-key=\"{}\">{}</td><td><code>{}</code></td></tr>",
            escape(m.label),
            escape(&m.key),
            escape(&show(v)),
            escape(&m.key)
        );
    }
    html.push_str("</table>\n");
    // Parameters.
    if let Some(p) = r.parameters {
        let mut rows = Vec::new();
        flatten("", p, &mut rows);
        html.push_str("<h2 id=\"parameters\">Parameters</h2>\n<table class=\"parameters\">\n");
        for (k, v) in rows {
            let _ = writeln!(
                html,
                "<tr><td><code>{}</code></td><td>{}</td></tr>",
                escape(&k),
                escape(&v)
            );
        }
        html.push_str("</table>\n");
    }
    // Loss curves.
    if let Some(curve) = r.curve.filter(|c| !c.is_empty()) {
        let marks: Vec<(u32, u8)> = curve
            .windows(2)
            .filter(|w| w[0].level != w[1].level)
            .map(|w| (w[1].iteration, w[1].level))
            .collect();
        html.push_str("<h2 id=\"loss\">Loss curves</h2>\n<p>One point per iteration; dashed lines where the level rose.</p>\n");
        type Series = (&'static str, fn(&CurvePoint) -> f64);
        let series: [Series; 3] = [
            ("image loss (batch mean)", |p| p.image),
            ("shell variance (unweighted)", |p| p.shell),
            ("isotropy (unweighted)", |p| p.iso),
        ];
        for (name, f) in series {
            let pts: Vec<(u32, f64)> = curve.iter().map(|p| (p.iteration, f(p))).collect();
            html.push_str(&svg_curve(name, &pts, &marks));
            html.push('\n');
        }
    }
    // Views.
    if !r.views.is_empty() {
        html.push_str("<h2 id=\"views\">Evaluation views</h2>\n<p>Level colours:");
        for (l, _) in LEVEL_COLOURS.iter().enumerate() {
            let c = level_colour(l as u8);
            let hex = |x: f32| umesh_io::srgb8(x);
            let _ = write!(
                html,
                " <span class=\"swatch\" style=\"background:#{:02x}{:02x}{:02x}\"></span>{l}",
                hex(c.x),
                hex(c.y),
                hex(c.z)
            );
        }
        html.push_str(". Heat map: black (no difference) → red → yellow → white (mean |ΔRGB| ≥ 0.75).</p>\n<table class=\"views\"><tr><th>view</th><th>original</th><th>micro-mesh</th><th>error</th><th>levels</th></tr>\n");
        for view in r.views {
            let v = view.index;
            let mut cells = String::new();
            for Panel { kind, path, side } in &view.panels {
                let _ = write!(
                    cells,
                    "<td><img src=\"{path}\" width=\"{side}\" height=\"{side}\" alt=\"{kind}, view {v}\"></td>"
                );
            }
            let (p, pm) = r
                .evaluation
                .and_then(|e| e.per_view.get(v).copied())
                .unwrap_or((f64::NAN, f64::NAN));
            let _ = writeln!(
                html,
                "<tr><td>{v}<br>PSNR {}<br>masked {}</td>{cells}</tr>",
                show(&Value::from(p)),
                show(&Value::from(pm))
            );
        }
        html.push_str("</table>\n");
    }
    html.push_str(
        "<p><small>Written by umesh; the numbers are report.json's.</small></p>\n</body></html>\n",
    );
    umesh_io::write_atomic(&dir.join("report.html"), overwrite, |w| w.write_all(html.as_bytes()))?;
    Ok(())
}
