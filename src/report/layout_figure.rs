//! Pictures of a layout: walls, goal sites, the spawn room (the paper's Figure 1).

use std::path::Path;

use anyhow::{Context, Result, bail};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::world::Layout;

const CELL_PX: u32 = 24;

const WALL: RGBColor = RGBColor(60, 60, 70);
const FLOOR: RGBColor = RGBColor(250, 250, 250);
const SPAWN: RGBColor = RGBColor(200, 222, 255);
const DOOR: RGBColor = RGBColor(235, 235, 200);
/// A map's own teacher start cells (`t`); on a built-in level the teacher starts on the spawn
/// cells.
const TEACHER_START: RGBColor = RGBColor(255, 214, 214);
const SITE: RGBColor = RGBColor(230, 170, 20);

/// Draws `layout` into `area`, one square per cell.
pub fn draw_layout<DB: DrawingBackend>(layout: &Layout, area: &DrawingArea<DB, Shift>) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (w, h) = area.dim_in_pixel();
    let px = (w / layout.width as u32).min(h / layout.height as u32).max(1) as i32;
    let own_teacher_cells = layout.teacher_cells != layout.spawn_cells;
    for cell in 0..layout.cells() {
        let (r, c) = layout.row_col(cell);
        let (x, y) = (c as i32 * px, r as i32 * px);
        let color = if layout.wall[cell] {
            WALL
        } else if layout.doors.contains(&cell) {
            DOOR
        } else if layout.spawn_cells.contains(&cell) {
            SPAWN
        } else if own_teacher_cells && layout.teacher_cells.contains(&cell) {
            TEACHER_START
        } else {
            FLOOR
        };
        area.draw(&Rectangle::new([(x, y), (x + px, y + px)], color.filled()))?;
        if layout.goal_sites.contains(&cell) {
            area.draw(&Circle::new((x + px / 2, y + px / 2), px / 3, SITE.filled()))?;
        }
    }
    Ok(())
}

/// The key to `draw_layout`'s colours, in one row: (x, y) is its top left corner.
pub fn draw_key<DB: DrawingBackend>(area: &DrawingArea<DB, Shift>, (x, y): (i32, i32)) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let entries = [
        (WALL, false, "wall"),
        (FLOOR, false, "floor"),
        (SPAWN, false, "spawn room (learner and teacher start here)"),
        (DOOR, false, "door"),
        (SITE, true, "goal site (one is the goal)"),
    ];
    let text = ("sans-serif", 14).into_text_style(area);
    let mut left = x;
    for (color, round, label) in entries {
        let size = 16;
        if round {
            area.draw(&Circle::new(
                (left + size / 2, y + size / 2),
                size / 3,
                color.filled(),
            ))?;
        } else {
            area.draw(&Rectangle::new(
                [(left, y), (left + size, y + size)],
                color.filled(),
            ))?;
            area.draw(&Rectangle::new(
                [(left, y), (left + size, y + size)],
                BLACK.mix(0.4),
            ))?;
        }
        area.draw_text(label, &text, (left + size + 6, y + 1))?;
        left += size + 6 + 7 * label.len() as i32 + 28;
    }
    Ok(())
}

/// Writes a picture of `layout` to `path`; `.png` or `.svg` by extension.
pub fn render_layout(layout: &Layout, path: &Path) -> Result<()> {
    let size = (layout.width as u32 * CELL_PX, layout.height as u32 * CELL_PX);
    match path.extension().and_then(|e| e.to_str()) {
        Some("png") => {
            let root = BitMapBackend::new(path, size).into_drawing_area();
            draw_layout(layout, &root)?;
            root.present()
                .with_context(|| format!("writing {}", path.display()))?;
        }
        Some("svg") => {
            let root = SVGBackend::new(path, size).into_drawing_area();
            draw_layout(layout, &root)?;
            root.present()
                .with_context(|| format!("writing {}", path.display()))?;
        }
        _ => bail!(
            "{}: the picture's file name must end in .png or .svg",
            path.display()
        ),
    }
    Ok(())
}
