//! Charts people would rather look at than read: loss curves and error bars, as PNG.

use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use std::path::Path;

/// The name of the reference column of the evaluation charts (the rest pose held still).
pub const REST_POSE: &str = "rest pose";

/// The project's bundled font (DejaVu Sans), so charts render the same on any machine.
static FONT: &[u8] = include_bytes!("../../../assets/fonts/DejaVuSans.ttf");

fn register_font() -> anyhow::Result<()> {
    plotters::style::register_font("sans-serif", FontStyle::Normal, FONT)
        .map_err(|_| anyhow::anyhow!("the bundled font could not be loaded"))
}

/// Training loss per epoch (vertex and Jacobian terms), log scale; `model` names the
/// network in the caption. `runs` marks where each later run of the training began: the
/// epochs before it and how it began.
pub fn loss_curve(
    model: &str,
    history: &[[f64; 3]],
    runs: &[(usize, &str)],
    path: &Path,
) -> anyhow::Result<()> {
    register_font()?;
    let root = BitMapBackend::new(path, (900, 520)).into_drawing_area();
    root.fill(&WHITE)?;
    let values: Vec<f64> = history
        .iter()
        .flat_map(|h| [h[0], h[1]])
        .filter(|v| *v > 0.0)
        .collect();
    let lo = values
        .iter()
        .copied()
        .fold(f64::INFINITY, f64::min)
        .max(1e-12);
    let hi = values.iter().copied().fold(0.0, f64::max).max(lo * 10.0);
    let mut chart = ChartBuilder::on(&root)
        .caption(format!("{model} training loss"), ("sans-serif", 26))
        .margin(16)
        .x_label_area_size(44)
        .y_label_area_size(80)
        .build_cartesian_2d(
            0.5f64..(history.len().max(1) as f64 + 0.5),
            (lo * 0.5..hi * 2.0).log_scale(),
        )?;
    chart
        .configure_mesh()
        .x_desc("epoch")
        .y_desc("mean squared error")
        .x_label_formatter(&|x| format!("{x:.0}"))
        .y_label_formatter(&|y| format!("{y:.0e}"))
        .label_style(("sans-serif", 15))
        .draw()?;
    for &(before, how) in runs {
        let x = before as f64 + 0.5;
        chart.draw_series(std::iter::once(PathElement::new(
            vec![(x, lo * 0.5), (x, hi * 2.0)],
            BLACK.mix(0.45).stroke_width(1),
        )))?;
        // Left of the line, so a run that began near the last epoch keeps its label.
        chart.draw_series(std::iter::once(Text::new(
            format!("{how} "),
            (x, hi * 1.4),
            ("sans-serif", 14)
                .into_font()
                .color(&BLACK.mix(0.7))
                .pos(Pos::new(HPos::Right, VPos::Center)),
        )))?;
    }
    let series = [("vertex (m^2)", 0usize, BLUE), ("Jacobian", 1, RED)];
    for (name, i, color) in series {
        chart
            .draw_series(LineSeries::new(
                history
                    .iter()
                    .enumerate()
                    .map(|(e, h)| ((e + 1) as f64, h[i].max(lo))),
                color.stroke_width(2),
            ))?
            .label(name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
        // Points too, so a single epoch is visible.
        chart.draw_series(
            history
                .iter()
                .enumerate()
                .map(|(e, h)| Circle::new(((e + 1) as f64, h[i].max(lo)), 4, color.filled())),
        )?;
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .draw()?;
    root.present()?;
    Ok(())
}

/// Grouped bars: one group per category, one bar per method, for one metric.
pub fn grouped_bars(
    title: &str,
    unit: &str,
    categories: &[String],
    methods: &[&str],
    values: &[Vec<f64>],
    path: &Path,
) -> anyhow::Result<()> {
    register_font()?;
    let root = BitMapBackend::new(path, (1000, 520)).into_drawing_area();
    root.fill(&WHITE)?;
    let hi = values
        .iter()
        .flatten()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0, f64::max)
        .max(1e-9)
        // Headroom for the legend above the tallest bar.
        * 1.4;
    let n = categories.len().max(1);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 24))
        .margin(16)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(0f64..n as f64, 0f64..hi)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        // Category names are drawn under their groups below (the axis' own labels fall on
        // round numbers, not on group centres).
        .x_label_formatter(&|_| String::new())
        .y_desc(unit)
        .label_style(("sans-serif", 14))
        .draw()?;
    let palette = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(214, 39, 40),
        RGBColor(148, 103, 189),
        RGBColor(140, 86, 75),
    ];
    let width = 0.8 / methods.len() as f64;
    for (m, name) in methods.iter().enumerate() {
        // The reference column (what standing still scores) is grey whatever comes before it.
        let color = if *name == REST_POSE {
            RGBColor(150, 150, 150)
        } else {
            palette[m % palette.len()]
        };
        chart
            .draw_series(
                values[m]
                    .iter()
                    .enumerate()
                    .filter(|(_, v)| v.is_finite())
                    .map(|(c, &v)| {
                        let x0 = c as f64 + 0.1 + m as f64 * width;
                        Rectangle::new([(x0, 0.0), (x0 + width * 0.95, v)], color.filled())
                    }),
            )?
            .label(*name)
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], color.filled()));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .draw()?;
    let style =
        TextStyle::from(("sans-serif", 15).into_font()).pos(Pos::new(HPos::Center, VPos::Top));
    for (c, name) in categories.iter().enumerate() {
        let (x, y) = chart.backend_coord(&(c as f64 + 0.5, 0.0));
        root.draw(&Text::new(name.as_str(), (x, y + 8), style.clone()))?;
    }
    root.present()?;
    Ok(())
}

/// Lines through measured points, one per series, with an optional horizontal reference line
/// (a budget) across the chart.
pub fn lines(
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[(&str, Vec<(f64, f64)>)],
    reference: Option<(f64, &str)>,
    path: &Path,
) -> anyhow::Result<()> {
    register_font()?;
    let root = BitMapBackend::new(path, (900, 520)).into_drawing_area();
    root.fill(&WHITE)?;
    let points = || series.iter().flat_map(|(_, p)| p.iter().copied());
    let x_hi = points().map(|p| p.0).fold(0.0, f64::max).max(1.0) * 1.05;
    let y_hi = points()
        .map(|p| p.1)
        .chain(reference.map(|r| r.0))
        .fold(0.0, f64::max)
        .max(1e-9)
        * 1.1;
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 24))
        .margin(16)
        .x_label_area_size(44)
        .y_label_area_size(80)
        .build_cartesian_2d(0f64..x_hi, 0f64..y_hi)?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .label_style(("sans-serif", 15))
        .draw()?;
    let palette = [
        RGBColor(31, 119, 180),
        RGBColor(255, 127, 14),
        RGBColor(44, 160, 44),
        RGBColor(148, 103, 189),
    ];
    for (i, (name, pts)) in series.iter().enumerate() {
        let color = palette[i % palette.len()];
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), color.stroke_width(2)))?
            .label(*name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], color.stroke_width(2))
            });
        chart.draw_series(pts.iter().map(|&p| Circle::new(p, 4, color.filled())))?;
    }
    if let Some((y, name)) = reference {
        chart
            .draw_series(LineSeries::new(
                [(0.0, y), (x_hi, y)],
                BLACK.mix(0.6).stroke_width(2),
            ))?
            .label(name)
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.6)));
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperLeft)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK)
        .label_font(("sans-serif", 15))
        .draw()?;
    root.present()?;
    Ok(())
}
