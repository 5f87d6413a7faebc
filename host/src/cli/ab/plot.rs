//! Provides the report's plots: line plots of several series as SVG text, linear or log-log.

use plotters::prelude::*;

use crate::cli::CliError;

/// A plotting failure as a CLI error.
fn plot_err(e: impl std::fmt::Display) -> CliError {
    CliError::runtime(format!("plot: {e}"))
}

/// The series colours, in order.
const COLOURS: [RGBColor; 4] = [
    RGBColor(31, 119, 180),
    RGBColor(214, 39, 40),
    RGBColor(44, 160, 44),
    RGBColor(148, 103, 189),
];

/// The decades an axis from `lo` to `hi` spans.
fn decades(lo: f64, hi: f64) -> f64 {
    if lo > 0.0 && hi > lo {
        (hi / lo).log10()
    } else {
        0.0
    }
}

/// `v` with three significant digits (an integer part keeps all its digits), no trailing zeros (`0.3`, not
/// `0.30000000000000004`); powers of ten far from 1 as `1e-5`.
fn short_number(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    if !(1e-3..1e5).contains(&a) {
        let s = format!("{v:.2e}");
        let (m, e) = s.split_once('e').unwrap_or((&s, "0"));
        let m = m.trim_end_matches('0').trim_end_matches('.');
        return format!("{m}e{e}");
    }
    let digits = (2 - a.log10().floor() as i32).max(0) as usize;
    let s = format!("{v:.digits$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// A tick label. On a log axis (spanning `span` decades) only 1, 2 and 5 times a power of ten
/// are labelled, and only powers of ten beyond 3.5 decades, so neighbouring labels never run
/// together ("0.070.08"); the other ticks stay unlabelled.
fn axis_label(v: f64, log: bool, span: f64) -> String {
    if !log || v <= 0.0 {
        return short_number(v);
    }
    let mantissa = v / 10f64.powf(v.log10().floor());
    let near = |m: f64| (mantissa - m).abs() < 1e-6 * m || (mantissa - 10.0 * m).abs() < 1e-5;
    let keep = near(1.0) || (span <= 3.5 && (near(2.0) || near(5.0)));
    if keep {
        short_number(v)
    } else {
        String::new()
    }
}

/// A line plot as an SVG string; `log` makes both axes logarithmic.
pub(super) fn line_plot(
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[(String, Vec<(f64, f64)>)],
    log: bool,
) -> Result<String, CliError> {
    let pts = series
        .iter()
        .flat_map(|(_, s)| s.iter())
        .filter(|(x, y)| x.is_finite() && y.is_finite() && (!log || (*x > 0.0 && *y > 0.0)));
    let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
    for &(x, y) in pts {
        x0 = x0.min(x);
        x1 = x1.max(x);
        y0 = y0.min(y);
        y1 = y1.max(y);
    }
    if x0 > x1 {
        (x0, x1, y0, y1) = (1e-3, 1.0, 1e-3, 1.0);
    }
    if log {
        (x0, x1, y0, y1) = (x0 * 0.8, x1 * 1.25, y0 * 0.8, y1 * 1.25);
    } else {
        let pad = (y1 - y0).abs().max(1e-9) * 0.05;
        (x0, y0, y1) = (x0.min(0.0), y0.min(0.0), y1 + pad);
        x1 = x1.max(x0 + 1e-9);
    }
    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, (640, 400)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let mut b = ChartBuilder::on(&root);
        b.caption(title, ("sans-serif", 18))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(70);
        macro_rules! draw {
            ($chart:expr) => {{
                let mut chart = $chart;
                let (xs, ys) = (decades(x0, x1), decades(y0, y1));
                let x_label = |v: &f64| axis_label(*v, log, xs);
                let y_label = |v: &f64| axis_label(*v, log, ys);
                chart
                    .configure_mesh()
                    .x_desc(x_desc)
                    .y_desc(y_desc)
                    .x_label_formatter(&x_label)
                    .y_label_formatter(&y_label)
                    .draw()
                    .map_err(plot_err)?;
                for (i, (name, s)) in series.iter().enumerate() {
                    let c = COLOURS[i % COLOURS.len()];
                    let data: Vec<(f64, f64)> = s
                        .iter()
                        .copied()
                        .filter(|(x, y)| {
                            x.is_finite() && y.is_finite() && (!log || (*x > 0.0 && *y > 0.0))
                        })
                        .collect();
                    chart
                        .draw_series(LineSeries::new(data.clone(), c.stroke_width(2)))
                        .map_err(plot_err)?
                        .label(name.as_str())
                        .legend(move |(x, y)| {
                            PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2))
                        });
                    chart
                        .draw_series(data.iter().map(|&p| Circle::new(p, 3, c.filled())))
                        .map_err(plot_err)?;
                }
                chart
                    .configure_series_labels()
                    .border_style(BLACK)
                    .background_style(WHITE.mix(0.9))
                    .draw()
                    .map_err(plot_err)?;
            }};
        }
        if log {
            draw!(b
                .build_cartesian_2d((x0..x1).log_scale(), (y0..y1).log_scale())
                .map_err(plot_err)?);
        } else {
            draw!(b.build_cartesian_2d(x0..x1, y0..y1).map_err(plot_err)?);
        }
        root.present().map_err(plot_err)?;
    }
    Ok(svg)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// (x, y, text) of every tick label of an SVG plot (text elements of the axes' label
    /// font size).
    fn labels(svg: &str) -> Vec<(f64, f64, String)> {
        let mut out = Vec::new();
        for part in svg.split("<text").skip(1) {
            let Some((attrs, rest)) = part.split_once('>') else {
                continue;
            };
            let attr = |name: &str| {
                attrs
                    .split(&format!(" {name}=\""))
                    .nth(1)
                    .and_then(|a| a.split('"').next())
                    .and_then(|a| a.parse::<f64>().ok())
            };
            let text = rest
                .split("</text>")
                .next()
                .unwrap_or("")
                .trim()
                .to_string();
            if let (Some(x), Some(y)) = (attr("x"), attr("y")) {
                if !text.is_empty() {
                    out.push((x, y, text));
                }
            }
        }
        out
    }

    /// On log-log plots over one to eight decades, no two tick labels of the x axis overlap
    /// (text width estimated as 0.6 of the font size per character, 9.7 px at the axis
    /// font), and no two y labels are closer than the font's height; every label is a short
    /// number.
    #[test]
    fn log_axis_labels_never_overlap() {
        for (x_hi, y_lo) in [
            (0.1f64, 0.05f64),
            (0.11, 1e-3),
            (3.0, 1e-4),
            (40.0, 1e-6),
            (1e4, 1e-9),
        ] {
            let pts: Vec<(f64, f64)> = (0..20)
                .map(|i| {
                    let t = f64::from(i) / 19.0;
                    (0.01 * (x_hi / 0.01f64).powf(t), (y_lo.ln() * t).exp())
                })
                .collect();
            let svg = line_plot("t", "time", "MRSE", &[("a".into(), pts)], true).unwrap();
            let all = labels(&svg);
            let ticks: Vec<&(f64, f64, String)> = all
                .iter()
                .filter(|(_, _, t)| t.parse::<f64>().is_ok())
                .collect();
            let bottom = ticks.iter().map(|l| l.1).fold(f64::MIN, f64::max);
            let mut xs: Vec<&(f64, f64, String)> =
                ticks.iter().copied().filter(|l| l.1 == bottom).collect();
            xs.sort_by(|a, b| a.0.total_cmp(&b.0));
            xs.dedup_by(|a, b| a.0 == b.0 && a.2 == b.2);
            assert!(xs.len() >= 2, "x range up to {x_hi}: labels {xs:?}");
            for w in xs.windows(2) {
                let half = |l: &(f64, f64, String)| l.2.len() as f64 * 9.7 * 0.6 / 2.0;
                assert!(
                    w[1].0 - w[0].0 > half(w[0]) + half(w[1]),
                    "x range up to {x_hi}: {:?} and {:?} overlap",
                    w[0],
                    w[1]
                );
            }
            let mut ys: Vec<&(f64, f64, String)> =
                ticks.iter().copied().filter(|l| l.1 != bottom).collect();
            ys.sort_by(|a, b| a.1.total_cmp(&b.1));
            ys.dedup_by(|a, b| a.1 == b.1 && a.2 == b.2);
            for w in ys.windows(2) {
                assert!(
                    w[1].1 - w[0].1 >= 9.7,
                    "y labels {:?} and {:?} overlap",
                    w[0],
                    w[1]
                );
            }
            for l in &ticks {
                assert!(l.2.len() <= 7, "label {:?} is not short", l.2);
            }
        }
    }

    #[test]
    fn numbers_are_short() {
        assert_eq!(short_number(0.30000000000000004), "0.3");
        assert_eq!(short_number(0.07), "0.07");
        assert_eq!(short_number(1234.6), "1235");
        assert_eq!(short_number(2e-5), "2e-5");
        assert_eq!(short_number(1.5e-7), "1.5e-7");
        assert_eq!(axis_label(0.07, true, 1.0), "");
        assert_eq!(axis_label(0.05, true, 1.0), "0.05");
        assert_eq!(axis_label(0.05, true, 5.0), "");
        assert_eq!(axis_label(0.1, true, 5.0), "0.1");
    }
}
