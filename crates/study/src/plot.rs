//! Small SVG charts, written by hand (no plotting dependency): a line chart for loss curves.

use std::fmt::Write;

/// One named series of `(x, y)` points.
#[derive(Debug, Clone)]
pub struct Series<'a> {
    /// Legend label.
    pub label: &'a str,
    /// Points in x order.
    pub points: Vec<(f64, f64)>,
    /// Stroke colour.
    pub colour: &'a str,
}

const W: f64 = 720.0;
const H: f64 = 400.0;
const LEFT: f64 = 70.0;
const RIGHT: f64 = 20.0;
const TOP: f64 = 40.0;
const BOTTOM: f64 = 50.0;

/// "Nice" tick values covering `[lo, hi]` (1, 2 or 5 times a power of ten apart).
pub fn ticks(lo: f64, hi: f64, about: usize) -> Vec<f64> {
    if hi.partial_cmp(&lo) != Some(std::cmp::Ordering::Greater) {
        return vec![lo];
    }
    let raw = (hi - lo) / about.max(1) as f64;
    let mag = 10f64.powf(raw.log10().floor());
    let step = [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * mag)
        .find(|s| *s >= raw)
        .unwrap_or(10.0 * mag);
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last).map(|i| i as f64 * step).collect()
}

fn label(v: f64) -> String {
    if v == 0.0 {
        "0".into()
    } else if v.abs() >= 1e4 || v.abs() < 1e-3 {
        format!("{v:.0e}")
    } else {
        let s = format!("{v:.4}");
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    }
}

/// A line chart; `log_y` plots log10 of y (values ≤ 0 are left out).
pub fn line_chart(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
    log_y: bool,
) -> String {
    chart(title, (x_label, y_label), series, log_y, &[])
}

/// A line chart over a light histogram of `values` along the x axis (20 bins, the tallest
/// a quarter of the plot's height): a distribution the lines are read against.
pub fn line_chart_with_histogram(
    title: &str,
    x_label: &str,
    y_label: &str,
    series: &[Series<'_>],
    values: &[f64],
) -> String {
    chart(title, (x_label, y_label), series, false, values)
}

/// Counts of `values` in `bins` equal bins over `[lo, hi]` (values outside are left out).
pub fn histogram(values: &[f64], lo: f64, hi: f64, bins: usize) -> Vec<usize> {
    let mut counts = vec![0; bins];
    if bins == 0 || hi <= lo {
        return counts;
    }
    for v in values.iter().filter(|v| (lo..=hi).contains(*v)) {
        let i = (((v - lo) / (hi - lo)) * bins as f64) as usize;
        counts[i.min(bins - 1)] += 1;
    }
    counts
}

/// The axes' ranges of `pts` and `hist` (x only): `(x0, x1, y0, y1)`, never empty.
fn extent(pts: &[(f64, f64)], hist: &[f64]) -> (f64, f64, f64, f64) {
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for (x, y) in pts {
        x0 = x0.min(*x);
        x1 = x1.max(*x);
        y0 = y0.min(*y);
        y1 = y1.max(*y);
    }
    for x in hist.iter().filter(|x| x.is_finite()) {
        x0 = x0.min(*x);
        x1 = x1.max(*x);
    }
    if pts.is_empty() {
        (x0, x1, y0, y1) = (0.0, 1.0, 0.0, 1.0);
    }
    if x1 <= x0 {
        x1 = x0 + 1.0;
    }
    if y1 <= y0 {
        y1 = y0 + 1.0;
    }
    (x0, x1, y0, y1)
}

/// The demonstrations' histogram under a chart's lines (grey bars a quarter of its height),
/// and its legend below the `series` lines' legends.
fn draw_histogram(out: &mut String, hist: &[f64], x0: f64, x1: f64, series: usize) {
    let pw = W - LEFT - RIGHT;
    let ph = H - TOP - BOTTOM;
    const BINS: usize = 20;
    let counts = histogram(hist, x0, x1, BINS);
    let tallest = counts.iter().copied().max().unwrap_or(0).max(1) as f64;
    for (i, c) in counts.iter().enumerate().filter(|(_, c)| **c > 0) {
        let h = 0.25 * ph * *c as f64 / tallest;
        let _ = writeln!(
            out,
            r##"<rect x="{:.1}" y="{:.1}" width="{:.1}" height="{h:.1}" fill="#d9d9d9"/>"##,
            LEFT + pw * i as f64 / BINS as f64,
            TOP + ph - h,
            pw / BINS as f64 - 1.0,
        );
    }
    if !hist.is_empty() {
        let ly = TOP + 14.0 + 16.0 * series as f64;
        let _ = writeln!(
            out,
            r##"<rect x="{:.1}" y="{:.1}" width="20" height="8" fill="#d9d9d9"/><text x="{:.1}" y="{:.1}">demonstrations (count)</text>"##,
            LEFT + pw - 200.0,
            ly - 4.0,
            LEFT + pw - 174.0,
            ly + 4.0,
        );
    }
}

fn chart(
    title: &str,
    (x_label, y_label): (&str, &str),
    series: &[Series<'_>],
    log_y: bool,
    hist: &[f64],
) -> String {
    let fy = |y: f64| if log_y { y.log10() } else { y };
    let pts: Vec<(f64, f64)> = series
        .iter()
        .flat_map(|s| s.points.iter().copied())
        .filter(|(x, y)| x.is_finite() && y.is_finite() && (!log_y || *y > 0.0))
        .map(|(x, y)| (x, fy(y)))
        .collect();
    let (x0, x1, y0, y1) = extent(&pts, hist);
    let pw = W - LEFT - RIGHT;
    let ph = H - TOP - BOTTOM;
    let sx = |x: f64| LEFT + (x - x0) / (x1 - x0) * pw;
    let sy = |y: f64| TOP + ph - (y - y0) / (y1 - y0) * ph;
    let mut out = String::new();
    header(&mut out, title);
    for t in ticks(x0, x1, 6) {
        x_tick(&mut out, sx(t), &label(t));
    }
    y_axis(&mut out, (y0, y1), |t| {
        if log_y {
            label(10f64.powf(t))
        } else {
            label(t)
        }
    });
    let _ = writeln!(
        out,
        r#"<text x="{:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
        LEFT + pw / 2.0,
        H - 12.0,
        escape(x_label)
    );
    y_title(&mut out, y_label);
    draw_histogram(&mut out, hist, x0, x1, series.len());
    for (i, s) in series.iter().enumerate() {
        let path: Vec<String> = s
            .points
            .iter()
            .filter(|(x, y)| x.is_finite() && y.is_finite() && (!log_y || *y > 0.0))
            .map(|(x, y)| format!("{:.1},{:.1}", sx(*x), sy(fy(*y))))
            .collect();
        let _ = writeln!(
            out,
            r#"<polyline fill="none" stroke="{}" stroke-width="1.5" points="{}"/>"#,
            s.colour,
            path.join(" ")
        );
        let ly = TOP + 14.0 + 16.0 * i as f64;
        let _ = writeln!(
            out,
            r#"<line x1="{:.1}" y1="{ly:.1}" x2="{:.1}" y2="{ly:.1}" stroke="{}" stroke-width="3"/><text x="{:.1}" y="{:.1}">{}</text>"#,
            LEFT + pw - 200.0,
            LEFT + pw - 180.0,
            s.colour,
            LEFT + pw - 174.0,
            ly + 4.0,
            escape(s.label)
        );
    }
    out.push_str("</svg>\n");
    out
}

/// Quartiles and whiskers (1.5 IQR, clipped to the data) of `v`: (low, q1, median, q3, high).
pub fn box_stats(v: &[f64]) -> (f64, f64, f64, f64, f64) {
    let mut s: Vec<f64> = v.iter().copied().filter(|x| x.is_finite()).collect();
    s.sort_by(f64::total_cmp);
    if s.is_empty() {
        return (0.0, 0.0, 0.0, 0.0, 0.0);
    }
    let q = dt_sim::Summary::of(&s);
    let (q1, med, q3) = (q.p25, q.median, q.p75);
    let iqr = q3 - q1;
    let lo = s
        .iter()
        .copied()
        .find(|x| *x >= q1 - 1.5 * iqr)
        .unwrap_or(s[0]);
    let hi = s
        .iter()
        .rev()
        .copied()
        .find(|x| *x <= q3 + 1.5 * iqr)
        .unwrap_or(s[s.len() - 1]);
    (lo, q1, med, q3, hi)
}

/// The SVG element, its background and the title.
fn header(out: &mut String, title: &str) {
    let _ = writeln!(
        out,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{W}" height="{H}" viewBox="0 0 {W} {H}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(out, r#"<rect width="{W}" height="{H}" fill="white"/>"#);
    let _ = writeln!(
        out,
        r#"<text x="{}" y="22" text-anchor="middle" font-size="15">{}</text>"#,
        W / 2.0,
        escape(title)
    );
}

/// A vertical grid line at `x` with its label under the plot.
fn x_tick(out: &mut String, x: f64, text: &str) {
    let ph = H - TOP - BOTTOM;
    let _ = writeln!(
        out,
        r##"<line x1="{x:.1}" y1="{TOP}" x2="{x:.1}" y2="{:.1}" stroke="#eee"/><text x="{x:.1}" y="{:.1}" text-anchor="middle">{}</text>"##,
        TOP + ph,
        TOP + ph + 16.0,
        text
    );
}

/// Horizontal grid lines with their labels over `y0..y1`, then the plot's frame.
fn y_axis(out: &mut String, (y0, y1): (f64, f64), text: impl Fn(f64) -> String) {
    let pw = W - LEFT - RIGHT;
    let ph = H - TOP - BOTTOM;
    for t in ticks(y0, y1, 5) {
        let y = TOP + ph - (t - y0) / (y1 - y0) * ph;
        let _ = writeln!(
            out,
            r##"<line x1="{LEFT}" y1="{y:.1}" x2="{:.1}" y2="{y:.1}" stroke="#eee"/><text x="{:.1}" y="{:.1}" text-anchor="end">{}</text>"##,
            LEFT + pw,
            LEFT - 6.0,
            y + 4.0,
            text(t)
        );
    }
    let _ = writeln!(
        out,
        r##"<rect x="{LEFT}" y="{TOP}" width="{pw}" height="{ph}" fill="none" stroke="#444"/>"##
    );
}

/// The y axis' title, turned.
fn y_title(out: &mut String, y_label: &str) {
    let ph = H - TOP - BOTTOM;
    let _ = writeln!(
        out,
        r#"<text x="16" y="{:.1}" text-anchor="middle" transform="rotate(-90 16 {:.1})">{}</text>"#,
        TOP + ph / 2.0,
        TOP + ph / 2.0,
        escape(y_label)
    );
}

/// A chart's frame with a linear y axis over `y0..y1`: returns the plot's width and height.
fn frame(out: &mut String, title: &str, y_label: &str, y0: f64, y1: f64) -> (f64, f64) {
    header(out, title);
    y_axis(out, (y0, y1), label);
    y_title(out, y_label);
    (W - LEFT - RIGHT, H - TOP - BOTTOM)
}

fn range(values: impl Iterator<Item = f64>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::MAX, f64::MIN);
    for v in values.filter(|v| v.is_finite()) {
        lo = lo.min(v);
        hi = hi.max(v);
    }
    if lo > hi {
        return (0.0, 1.0);
    }
    let pad = ((hi - lo) * 0.05).max(1e-9);
    (lo - pad, hi + pad)
}

/// Box plots, one per `(label, values)` group: box from the first to the third quartile, a
/// line at the median, whiskers to 1.5 IQR and every point beyond as a dot.
pub fn box_plot(title: &str, y_label: &str, groups: &[(String, Vec<f64>)]) -> String {
    let (y0, y1) = range(groups.iter().flat_map(|(_, v)| v.iter().copied()));
    let mut out = String::new();
    let (pw, ph) = frame(&mut out, title, y_label, y0, y1);
    let sy = |y: f64| TOP + ph - (y - y0) / (y1 - y0) * ph;
    let slot = pw / groups.len().max(1) as f64;
    for (i, (name, v)) in groups.iter().enumerate() {
        let cx = LEFT + slot * (i as f64 + 0.5);
        let half = (slot * 0.3).min(30.0);
        let (lo, q1, med, q3, hi) = box_stats(v);
        let _ = writeln!(
            out,
            r##"<line x1="{cx:.1}" y1="{:.1}" x2="{cx:.1}" y2="{:.1}" stroke="#333"/><rect x="{:.1}" y="{:.1}" width="{:.1}" height="{:.1}" fill="#9ecae1" stroke="#333"/><line x1="{:.1}" y1="{:.1}" x2="{:.1}" y2="{:.1}" stroke="#08306b" stroke-width="2"/>"##,
            sy(hi),
            sy(lo),
            cx - half,
            sy(q3),
            2.0 * half,
            (sy(q1) - sy(q3)).max(0.5),
            cx - half,
            sy(med),
            cx + half,
            sy(med)
        );
        for x in v.iter().filter(|x| **x < lo || **x > hi) {
            let _ = writeln!(
                out,
                r##"<circle cx="{cx:.1}" cy="{:.1}" r="2" fill="none" stroke="#e6550d"/>"##,
                sy(*x)
            );
        }
        let _ = writeln!(
            out,
            r#"<text x="{cx:.1}" y="{:.1}" text-anchor="middle">{}</text>"#,
            TOP + ph + 16.0,
            escape(name)
        );
    }
    out.push_str("</svg>\n");
    out
}

/// A chart's frame for `n` bars over `y0..y1`: the y scale and each bar's slot width.
fn bar_frame(
    out: &mut String,
    (title, y_label): (&str, &str),
    (y0, y1): (f64, f64),
    n: usize,
) -> (impl Fn(f64) -> f64, f64) {
    let (pw, ph) = frame(out, title, y_label, y0, y1);
    let sy = move |y: f64| TOP + ph - (y - y0) / (y1 - y0) * ph;
    (sy, pw / n.max(1) as f64)
}

/// A bar per `(label, value)`, value printed above the bar.
pub fn bar_chart(title: &str, y_label: &str, bars: &[(String, f64)]) -> String {
    let (_, y1) = range(bars.iter().map(|(_, v)| *v).chain([0.0]));
    let y0 = 0.0f64.min(bars.iter().map(|(_, v)| *v).fold(0.0, f64::min));
    let mut out = String::new();
    let (sy, slot) = bar_frame(&mut out, (title, y_label), (y0, y1), bars.len());
    for (i, (name, v)) in bars.iter().enumerate() {
        let x = LEFT + slot * i as f64 + slot * 0.15;
        let (top, bottom) = (sy(v.max(0.0)), sy(v.min(0.0)));
        let _ = write!(
            out,
            r##"<rect x="{x:.1}" y="{top:.1}" width="{:.1}" height="{:.1}" fill="#3182bd"/><text x="{:.1}" y="{:.1}" text-anchor="middle" font-size="10">{}</text>"##,
            slot * 0.7,
            (bottom - top).max(0.5),
            x + slot * 0.35,
            top - 4.0,
            label(bar_value(*v)),
        );
        group_label(&mut out, x + slot * 0.35, slot, name);
    }
    out.push_str("</svg>\n");
    out
}

/// Two bar charts sharing their labels, one above the other in one SVG: for quantities in
/// different units per group (return and forward speed per policy).
pub fn paired_bars(
    title: &str,
    top: (&str, &[(String, f64)]),
    bottom: (&str, &[(String, f64)]),
) -> String {
    let upper = bar_chart(title, top.0, top.1);
    let lower = bar_chart("", bottom.0, bottom.1);
    let inner = |svg: &str| {
        let start = svg.find('>').map_or(0, |i| i + 1);
        let end = svg.rfind("</svg>").unwrap_or(svg.len());
        svg[start..end].to_string()
    };
    format!(
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{W}\" height=\"{}\" viewBox=\"0 0 {W} {}\" font-family=\"sans-serif\" font-size=\"12\">\n<g>{}</g>\n<g transform=\"translate(0 {H})\">{}</g>\n</svg>\n",
        2.0 * H,
        2.0 * H,
        inner(&upper),
        inner(&lower)
    )
}

/// Stacked bars, one per `(label, values)` row: each value a segment in its part's colour,
/// positive ones stacked up from 0 and negative ones down, with a legend of `parts`.
pub fn stacked_bars(
    title: &str,
    y_label: &str,
    parts: &[(&str, &str)],
    rows: &[(String, Vec<f64>)],
) -> String {
    let up = |v: &[f64]| v.iter().filter(|x| **x > 0.0).sum::<f64>();
    let down = |v: &[f64]| v.iter().filter(|x| **x < 0.0).sum::<f64>();
    let (_, y1) = range(rows.iter().map(|(_, v)| up(v)).chain([0.0]));
    let (y0, _) = range(rows.iter().map(|(_, v)| down(v)).chain([0.0]));
    let mut out = String::new();
    let (sy, slot) = bar_frame(&mut out, (title, y_label), (y0, y1), rows.len());
    for (i, (name, values)) in rows.iter().enumerate() {
        let x = LEFT + slot * i as f64 + slot * 0.2;
        let (mut pos, mut neg) = (0.0f64, 0.0f64);
        for (v, (_, colour)) in values.iter().zip(parts) {
            let (from, to) = if *v >= 0.0 {
                pos += v;
                (pos - v, pos)
            } else {
                neg += v;
                (neg - v, neg)
            };
            let (top, bottom) = (sy(from.max(to)), sy(from.min(to)));
            let _ = writeln!(
                out,
                r#"<rect x="{x:.1}" y="{top:.1}" width="{:.1}" height="{:.1}" fill="{colour}"/>"#,
                slot * 0.6,
                (bottom - top).max(0.0)
            );
        }
        group_label(&mut out, x + slot * 0.3, slot, name);
    }
    // The legend in one row between the title and the plot, clear of the bars.
    let step = (W - LEFT - RIGHT) / parts.len().max(1) as f64;
    for (k, (part, colour)) in parts.iter().enumerate() {
        let lx = LEFT + step * k as f64;
        let _ = writeln!(
            out,
            r#"<rect x="{lx:.1}" y="{:.1}" width="10" height="8" fill="{colour}"/><text x="{:.1}" y="{:.1}" font-size="10">{}</text>"#,
            TOP - 11.0,
            lx + 13.0,
            TOP - 3.0,
            escape(part)
        );
    }
    out.push_str("</svg>\n");
    out
}

/// A bar's value as printed: one decimal from 1 up, three significant digits below.
fn bar_value(v: f64) -> f64 {
    if v.abs() >= 1.0 || v == 0.0 {
        (v * 10.0).round() / 10.0
    } else {
        let scale = 10f64.powi(2 - v.abs().log10().floor() as i32);
        (v * scale).round() / scale
    }
}

/// A group's name under the plot at `x`: centred, or turned 35° when the slots are too narrow
/// for it to fit.
fn group_label(out: &mut String, x: f64, slot: f64, name: &str) {
    let y = H - BOTTOM + 16.0;
    if slot >= 7.0 * name.chars().count() as f64 {
        let _ = writeln!(
            out,
            r#"<text x="{x:.1}" y="{y:.1}" text-anchor="middle">{}</text>"#,
            escape(name)
        );
    } else {
        let _ = writeln!(
            out,
            r#"<text x="{x:.1}" y="{:.1}" text-anchor="end" transform="rotate(-35 {x:.1} {:.1})">{}</text>"#,
            y - 4.0,
            y - 4.0,
            escape(name)
        );
    }
}

/// Escapes text for SVG.
pub fn escape(s: &str) -> String {
    s.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
}

/// Trailing mean over `w` points.
pub fn moving_mean(points: &[(f64, f64)], w: usize) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(points.len());
    let mut sum = 0.0;
    for (i, (x, y)) in points.iter().enumerate() {
        sum += y;
        if i >= w {
            sum -= points[i - w].1;
        }
        out.push((*x, sum / (i + 1).min(w) as f64));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn histograms_bin_inside_the_range() {
        assert_eq!(
            histogram(&[0.0, 0.5, 1.0, 2.0, -1.0], 0.0, 1.0, 2),
            vec![1, 2]
        );
        assert_eq!(histogram(&[1.0], 1.0, 1.0, 3), vec![0, 0, 0]);
        let line = Series {
            label: "l",
            points: vec![(0.0, 0.0), (3.0, 1.0)],
            colour: "#000",
        };
        let svg = line_chart_with_histogram("t", "x", "y", &[line], &[1.0, 2.0, 2.0]);
        assert_eq!(svg.matches("#d9d9d9").count(), 3, "two bars and the legend");
    }

    #[test]
    fn ticks_are_round_and_inside() {
        assert_eq!(ticks(0.0, 10.0, 5), vec![0.0, 2.0, 4.0, 6.0, 8.0, 10.0]);
        let t = ticks(0.013, 0.091, 4);
        assert!(t.iter().all(|v| (0.013..=0.091).contains(v)), "{t:?}");
        assert_eq!(ticks(3.0, 3.0, 5), vec![3.0]);
    }

    #[test]
    fn box_stats_are_quartiles_and_whiskers() {
        let v: Vec<f64> = (1..=9).map(f64::from).chain([100.0]).collect();
        let (lo, q1, med, q3, hi) = box_stats(&v);
        assert_eq!((lo, med), (1.0, 5.5));
        assert!((q1 - 3.25).abs() < 1e-9 && (q3 - 7.75).abs() < 1e-9);
        assert_eq!(hi, 9.0, "100 is an outlier");
        let svg = box_plot(
            "r",
            "return",
            &[("fp32".into(), v), ("q4".into(), vec![2.0])],
        );
        assert_eq!(svg.matches("<rect x=").count(), 3, "frame + two boxes");
        assert_eq!(svg.matches("<circle").count(), 1);
        let bars = bar_chart("s", "%", &[("a".into(), 30.0), ("b".into(), -5.0)]);
        assert!(bars.contains(">30<") && bars.contains(">-5<"));
        let two = paired_bars(
            "r",
            ("return", &[("a".into(), 3.0)]),
            ("m/s", &[("a".into(), 0.1)]),
        );
        assert_eq!(two.matches("<svg").count(), 1, "one document");
        assert!(two.contains("translate(0 400)") && two.contains(">3<") && two.contains(">0.1<"));
        let parts = [("up", "#111"), ("down", "#222")];
        let stacked = stacked_bars("t", "v", &parts, &[("p".into(), vec![2.0, -1.0])]);
        assert_eq!(
            stacked.matches(r##"fill="#111""##).count(),
            2,
            "a segment and its legend"
        );
        assert!(stacked.contains(">up<") && stacked.contains(">down<"));
    }

    #[test]
    fn a_chart_is_well_formed_svg_with_every_series() {
        let s = [
            Series {
                label: "train <loss>",
                points: vec![(1.0, 0.5), (2.0, 0.25), (3.0, f64::NAN)],
                colour: "steelblue",
            },
            Series {
                label: "b",
                points: vec![],
                colour: "red",
            },
        ];
        let svg = line_chart("t", "step", "loss", &s, true);
        assert!(svg.starts_with("<svg") && svg.trim_end().ends_with("</svg>"));
        assert_eq!(svg.matches("<polyline").count(), 2);
        assert!(svg.contains("train &lt;loss&gt;"));
        assert!(!svg.contains("NaN"));
    }

    #[test]
    fn the_moving_mean_trails() {
        let m = moving_mean(&[(1.0, 2.0), (2.0, 4.0), (3.0, 6.0)], 2);
        assert_eq!(m, vec![(1.0, 2.0), (2.0, 3.0), (3.0, 5.0)]);
    }
}
