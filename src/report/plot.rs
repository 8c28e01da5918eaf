//! Drawing curve panels and bar charts with plotters, to PNG and SVG.

use std::path::Path;
use std::sync::Once;

use anyhow::{Result, anyhow};
use plotters::coord::Shift;
use plotters::prelude::*;
use plotters::style::FontStyle;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// One line with its band over seeds.
pub struct Curve {
    pub label: String,
    pub color: RGBColor,
    /// Bold for goal-visible variants, light for goal-hidden ones (the paper's convention).
    pub bold: bool,
    /// (x, mean, low, high).
    pub points: Vec<(f64, f64, f64, f64)>,
}

pub struct Panel {
    pub title: String,
    pub x_label: String,
    pub y_label: String,
    pub curves: Vec<Curve>,
    /// Labelled horizontal lines (oracle, blind tour).
    pub references: Vec<(String, f64)>,
    /// Labelled vertical lines (x, label), e.g. where the masking probability changes; each
    /// label is written at the top, right of its line.
    pub marks: Vec<(f64, String)>,
}

/// One bar with its error whisker.
pub struct Bar {
    /// Written under the bar, above its group's label.
    pub label: String,
    pub color: RGBColor,
    pub mean: f64,
    pub low: f64,
    pub high: f64,
}

pub const PANEL_SIZE: (u32, u32) = (640, 480);

static FONT: Once = Once::new();

/// The font of every figure, compiled in (DejaVu Sans), so figures do not depend on fontconfig.
const FONT_BYTES: &[u8] = include_bytes!("../../assets/DejaVuSans.ttf");

/// Registers the bundled font with plotters.
fn register_font() {
    FONT.call_once(|| {
        plotters::style::register_font("sans-serif", FontStyle::Normal, FONT_BYTES)
            .unwrap_or_else(|_| panic!("the bundled font is valid"));
    });
}

fn err<E: std::fmt::Debug>(e: E) -> anyhow::Error {
    anyhow!("drawing: {e:?}")
}

/// Width of the legend beside each curve panel, outside the plot area.
const LEGEND_WIDTH: u32 = 150;

/// The top of a panel's y axis: its highest band or reference line, with headroom.
fn y_top(panel: &Panel) -> f64 {
    panel
        .curves
        .iter()
        .flat_map(|c| c.points.iter().map(|p| p.3))
        .chain(panel.references.iter().map(|r| r.1))
        .fold(1.0, f64::max)
        * 1.08
}

/// The line style of a curve: bold and solid for goal-visible variants, light otherwise.
fn curve_style(curve: &Curve) -> ShapeStyle {
    if curve.bold {
        curve.color.to_rgba().stroke_width(3)
    } else {
        curve.color.mix(0.75).stroke_width(1)
    }
}

/// Rows and columns for `n` panels: four as a 2x2 grid (as the paper's figure 4), up to
/// three in a row, more in rows of three.
pub fn grid(n: usize) -> (usize, usize) {
    match n {
        4 => (2, 2),
        0..=3 => (1, n.max(1)),
        _ => (n.div_ceil(3), 3),
    }
}

/// The pixel size of `n` curve panels laid out by `grid`.
pub fn panels_size(n: usize) -> (u32, u32) {
    let (rows, cols) = grid(n);
    (PANEL_SIZE.0 * cols as u32, PANEL_SIZE.1 * rows as u32)
}

/// One curve panel: the plot, its reference lines labelled on the plot itself, and with
/// `with_key` the legend to its right. The y range is shared by the panels of a figure, so they
/// compare at a glance.
fn draw_panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, Shift>,
    panel: &Panel,
    (y_min, y_max): (f64, f64),
    with_key: bool,
) -> Result<()> {
    let (plot_area, legend_area) =
        area.split_horizontally(area.dim_in_pixel().0.saturating_sub(LEGEND_WIDTH));
    let xs = || panel.curves.iter().flat_map(|c| c.points.iter().map(|p| p.0));
    let x_max = xs().fold(1.0, f64::max);
    // Data that starts late (a last stage, plotted in global steps) gets the axis to itself.
    let x_first = xs().fold(x_max, f64::min);
    let x_min = if x_first > 0.25 * x_max {
        x_first - 0.05 * (x_max - x_first)
    } else {
        0.0
    };
    let mut chart = ChartBuilder::on(&plot_area)
        .caption(&panel.title, ("sans-serif", 20))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(x_min..x_max, y_min..y_max)
        .map_err(err)?;
    chart
        .configure_mesh()
        .light_line_style(TRANSPARENT)
        .bold_line_style(BLACK.mix(0.1))
        .x_desc(&panel.x_label)
        .y_desc(&panel.y_label)
        .x_label_formatter(&|x: &f64| match *x {
            // Two decimals where the axis spans less than a million (a late stage alone).
            x if x >= 1e6 && x_max - x_min < 1e6 => format!("{:.2}M", x / 1e6),
            x if x >= 1e6 => format!("{:.1}M", x / 1e6),
            x if x >= 1e4 => format!("{:.0}k", x / 1e3),
            x if x >= 1e3 => format!("{:.1}k", x / 1e3),
            x => format!("{x:.0}"),
        })
        // Steps to goal are whole steps; rates keep a decimal.
        .y_label_formatter(&|y: &f64| match y_max - y_min {
            range if range > 2.0 => format!("{y:.0}"),
            range if range > 0.5 => format!("{y:.1}"),
            _ => format!("{y:.2}"),
        })
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(err)?;
    for curve in &panel.curves {
        let mut band: Vec<(f64, f64)> = curve.points.iter().map(|p| (p.0, p.3)).collect();
        band.extend(curve.points.iter().rev().map(|p| (p.0, p.2)));
        chart
            .draw_series(std::iter::once(Polygon::new(band, curve.color.mix(0.15))))
            .map_err(err)?;
        chart
            .draw_series(LineSeries::new(
                curve.points.iter().map(|p| (p.0, p.1)),
                curve_style(curve),
            ))
            .map_err(err)?;
    }
    draw_references(&mut chart, &panel.references, (x_min, x_max), y_max, true)?;
    let mark_style = TextStyle::from(("sans-serif", 12).into_font())
        .color(&GREY)
        .pos(Pos::new(HPos::Left, VPos::Top));
    for (x, label) in &panel.marks {
        chart
            .draw_series(DashedLineSeries::new(
                vec![(*x, y_min), (*x, y_max)],
                2,
                4,
                GREY.stroke_width(1),
            ))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(Text::new(
                label.clone(),
                (*x + 0.01 * (x_max - x_min), y_max - 0.015 * (y_max - y_min)),
                mark_style.clone(),
            )))
            .map_err(err)?;
    }
    if with_key {
        draw_legend(&legend_area, &panel.curves)?;
    }
    Ok(())
}

/// The labels of a panel's curves, in order.
fn labels(panel: &Panel) -> Vec<&str> {
    panel.curves.iter().map(|c| c.label.as_str()).collect()
}

pub const GREY: RGBColor = RGBColor(90, 90, 90);

/// A conservative width in pixels of one character of a size-12 label.
const LABEL_CHAR: i32 = 7;

/// Horizontal reference lines across `x`; with `labelled`, each with its label and value above
/// its right end (over curves, which the label leaves visible).
/// Distinct dashes: short for the first (the oracle), long for the next (the blind tour).
fn draw_references<DB: DrawingBackend>(
    chart: &mut ChartContext<
        DB,
        Cartesian2d<plotters::coord::types::RangedCoordf64, plotters::coord::types::RangedCoordf64>,
    >,
    references: &[(String, f64)],
    (x_min, x_max): (f64, f64),
    y_max: f64,
    labelled: bool,
) -> Result<()> {
    let label_style = TextStyle::from(("sans-serif", 12).into_font()).color(&GREY);
    // Labels go above their lines; of two lines too close for that, the lower one's goes below.
    let end_x = x_max - 0.01 * (x_max - x_min);
    let rows: Vec<i32> = references
        .iter()
        .map(|(_, y)| chart.backend_coord(&(end_x, *y)).1)
        .collect();
    for (i, (label, y)) in references.iter().enumerate() {
        let (dash, gap) = if i == 0 { (3, 3) } else { (10, 5) };
        chart
            .draw_series(DashedLineSeries::new(
                vec![(x_min, *y), (x_max, *y)],
                dash,
                gap,
                GREY.stroke_width(1),
            ))
            .map_err(err)?;
        if labelled {
            let lower_of_two_close = rows.iter().any(|&row| row < rows[i] && rows[i] - row < 16);
            let side = if lower_of_two_close {
                VPos::Top
            } else {
                VPos::Bottom
            };
            chart
                .draw_series(std::iter::once(Text::new(
                    reference_text(label, *y, y_max),
                    (end_x, *y),
                    label_style.pos(Pos::new(HPos::Right, side)),
                )))
                .map_err(err)?;
        }
    }
    Ok(())
}

/// A reference line's label: its name and value, steps to goal to a decimal, rates (an axis up
/// to about 1) to two.
fn reference_text(label: &str, y: f64, y_max: f64) -> String {
    if y_max > 2.0 {
        format!("{label} {y:.1}")
    } else {
        format!("{label} {y:.2}")
    }
}

/// The room a reference label beside a bar chart takes, in pixels.
fn outside_labels_width(references: &[(String, f64)]) -> u32 {
    references
        .iter()
        .map(|(label, _)| LABEL_CHAR as u32 * (label.chars().count() as u32 + 5) + 10)
        .max()
        .unwrap_or(0)
}

/// The curves' key, one line per curve, beside the plot.
fn draw_legend<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, curves: &[Curve]) -> Result<()> {
    let text = ("sans-serif", 13).into_text_style(area);
    for (i, curve) in curves.iter().enumerate() {
        let y = 50 + 22 * i as i32;
        area.draw(&PathElement::new(vec![(4, y), (28, y)], curve_style(curve)))
            .map_err(err)?;
        area.draw_text(&curve.label, &text, (34, y - 7)).map_err(err)?;
    }
    Ok(())
}

/// A bar chart of groups of bars, each group labelled under its bars' own labels, with
/// labelled reference lines. Fractions: the y axis runs from 0 to 1.
fn draw_bars<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, panel: &BarPanel) -> Result<()> {
    let n = panel.groups.len().max(1);
    let y_max = 1.05;
    let mut chart = ChartBuilder::on(area)
        .caption(&panel.title, ("sans-serif", 20))
        .margin(12)
        .margin_right(12 + outside_labels_width(&panel.references))
        .x_label_area_size(46)
        .y_label_area_size(55)
        .build_cartesian_2d(0.0..n as f64, 0.0..y_max)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .disable_x_axis()
        .light_line_style(TRANSPARENT)
        .bold_line_style(BLACK.mix(0.1))
        .y_desc(&panel.y_label)
        .y_label_formatter(&|y: &f64| format!("{y:.1}"))
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(err)?;
    let centred =
        |size| TextStyle::from(("sans-serif", size).into_font()).pos(Pos::new(HPos::Center, VPos::Top));
    let value_style = TextStyle::from(("sans-serif", 11).into_font())
        .color(&GREY)
        .pos(Pos::new(HPos::Center, VPos::Bottom));
    let plot = chart.plotting_area().clone();
    for (g, group) in panel.groups.iter().enumerate() {
        let width = 0.8 / group.bars.len().max(1) as f64;
        for (b, bar) in group.bars.iter().enumerate() {
            let x = g as f64 + 0.1 + width * b as f64;
            let centre = x + width / 2.0;
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x + 0.06 * width, 0.0), (x + 0.94 * width, bar.mean)],
                    bar.color.filled(),
                )))
                .map_err(err)?;
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![(centre, bar.low), (centre, bar.high)],
                    BLACK.stroke_width(2),
                )))
                .map_err(err)?;
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("{:.2}", bar.mean),
                    (centre, bar.high.max(bar.mean) + 0.01),
                    value_style.clone(),
                )))
                .map_err(err)?;
            let (px, py) = plot.map_coordinate(&(centre, 0.0));
            area.draw_text(
                &bar.label,
                &centred(12),
                (px - area.get_base_pixel().0, py - area.get_base_pixel().1 + 4),
            )
            .map_err(err)?;
        }
        let (px, py) = plot.map_coordinate(&(g as f64 + 0.5, 0.0));
        area.draw_text(
            &group.label,
            &centred(15),
            (px - area.get_base_pixel().0, py - area.get_base_pixel().1 + 22),
        )
        .map_err(err)?;
    }
    // Beside the plot, right of the line's end: over bars a label would read as part of a bar.
    draw_references(&mut chart, &panel.references, (0.0, n as f64), y_max, false)?;
    let beside = TextStyle::from(("sans-serif", 12).into_font())
        .color(&GREY)
        .pos(Pos::new(HPos::Left, VPos::Center));
    for (label, y) in &panel.references {
        let (px, py) = plot.map_coordinate(&(n as f64, *y));
        area.draw_text(
            &reference_text(label, *y, y_max),
            &beside,
            (px - area.get_base_pixel().0 + 6, py - area.get_base_pixel().1),
        )
        .map_err(err)?;
    }
    Ok(())
}

/// Bars side by side under one label (a variant).
pub struct BarGroup {
    pub label: String,
    pub bars: Vec<Bar>,
}

/// One bar chart: groups of bars of fractions (0 to 1) with whiskers.
pub struct BarPanel {
    pub title: String,
    pub y_label: String,
    pub groups: Vec<BarGroup>,
    /// Labelled horizontal lines (a chance level).
    pub references: Vec<(String, f64)>,
}

/// What a figure holds: curve panels side by side, or bar charts side by side.
pub enum Content<'a> {
    Panels(&'a [Panel]),
    Bars(&'a [BarPanel]),
}

fn draw_content<DB: DrawingBackend>(
    root: DrawingArea<DB, Shift>,
    caption: &str,
    content: &Content,
) -> Result<()> {
    root.fill(&WHITE).map_err(err)?;
    let (width, height) = root.dim_in_pixel();
    let lines = caption_lines(caption, width);
    let (body, footer) = root.split_vertically(height - footer_height(lines.len()));
    for (i, line) in lines.iter().enumerate() {
        footer
            .draw_text(
                line,
                &("sans-serif", 13).into_text_style(&footer),
                (10, 8 + CAPTION_LINE * i as i32),
            )
            .map_err(err)?;
    }
    match content {
        Content::Panels(panels) => {
            // Every axis starts at 0, rates too: a cut axis turns 0.98 -> 1.00 into a cliff.
            let mut y_max = panels.iter().map(y_top).fold(1.0, f64::max);
            if y_max <= 1.08 {
                // Rates: up to 1, with room above for the marks' labels.
                y_max = 1.12;
            }
            // One key for the figure where every panel has the same curves, in the first panel.
            let same_curves = panels.windows(2).all(|w| labels(&w[0]) == labels(&w[1]));
            for (i, (area, panel)) in body
                .split_evenly(grid(panels.len()))
                .iter()
                .zip(panels.iter())
                .enumerate()
            {
                draw_panel(area, panel, (0.0, y_max), i == 0 || !same_curves)?;
            }
        }
        Content::Bars(panels) => {
            for (area, panel) in body
                .split_evenly((1, panels.len().max(1)))
                .iter()
                .zip(panels.iter())
            {
                draw_bars(area, panel)?;
            }
        }
    }
    root.present().map_err(err)?;
    Ok(())
}

/// Makes the bundled font available to drawings made outside `save`.
pub fn use_bundled_font() {
    register_font();
}

/// Pixels per caption line, and a conservative width of one character at size 13.
const CAPTION_LINE: i32 = 16;
const CAPTION_CHAR: u32 = 7;

/// The caption broken at spaces into lines that fit `width`.
fn caption_lines(caption: &str, width: u32) -> Vec<String> {
    let max_chars = ((width.saturating_sub(20)) / CAPTION_CHAR).max(20) as usize;
    let mut lines: Vec<String> = Vec::new();
    for word in caption.split(' ') {
        match lines.last_mut() {
            Some(line) if line.len() + 1 + word.len() <= max_chars => {
                line.push(' ');
                line.push_str(word);
            }
            _ => lines.push(word.to_owned()),
        }
    }
    lines
}

fn footer_height(lines: usize) -> u32 {
    14 + CAPTION_LINE as u32 * lines as u32
}

/// Pixels of the PNG per pixel of the SVG: sharp on high-density screens.
pub const PNG_SCALE: u32 = 2;

/// Writes `stem.png` from `stem.svg`, rasterised at `PNG_SCALE` with the bundled font: the
/// same drawing as the SVG, text and all.
pub fn png_from_svg(stem: &Path) -> Result<()> {
    use resvg::{tiny_skia, usvg};
    let svg_path = stem.with_extension("svg");
    let svg = std::fs::read_to_string(&svg_path)
        .map_err(|e| anyhow::anyhow!("reading {}: {e}", svg_path.display()))?;
    let mut fonts = usvg::fontdb::Database::new();
    fonts.load_font_data(FONT_BYTES.to_vec());
    fonts.set_sans_serif_family("DejaVu Sans");
    let options = usvg::Options {
        font_family: "DejaVu Sans".into(),
        fontdb: std::sync::Arc::new(fonts),
        ..Default::default()
    };
    let tree =
        usvg::Tree::from_str(&svg, &options).map_err(|e| anyhow::anyhow!("{}: {e}", svg_path.display()))?;
    let size = tree.size().to_int_size();
    let mut pixmap = tiny_skia::Pixmap::new(size.width() * PNG_SCALE, size.height() * PNG_SCALE)
        .ok_or_else(|| anyhow::anyhow!("{}: an empty drawing", svg_path.display()))?;
    pixmap.fill(tiny_skia::Color::WHITE);
    let scale = PNG_SCALE as f32;
    resvg::render(
        &tree,
        tiny_skia::Transform::from_scale(scale, scale),
        &mut pixmap.as_mut(),
    );
    let png = stem.with_extension("png");
    pixmap
        .save_png(&png)
        .map_err(|e| anyhow::anyhow!("writing {}: {e}", png.display()))
}

/// Writes `stem.svg` and `stem.png` (`png_from_svg`): `size` for the content, plus the
/// caption's lines below.
pub fn save(stem: &Path, caption: &str, content: &Content, size: (u32, u32)) -> Result<()> {
    register_font();
    let size = (
        size.0,
        size.1 + footer_height(caption_lines(caption, size.0).len()),
    );
    draw_content(
        SVGBackend::new(&stem.with_extension("svg"), size).into_drawing_area(),
        caption,
        content,
    )?;
    png_from_svg(stem)
}
