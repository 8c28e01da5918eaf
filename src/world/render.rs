//! Pictures of a layout: walls, goal sites, the spawn room (the paper's Figure 1).

use std::path::Path;

use anyhow::{Context, Result, bail};
use plotters::coord::Shift;
use plotters::prelude::*;

use super::layout::Layout;

const CELL_PX: u32 = 24;

/// Draws `layout` into `area`, one square per cell.
pub fn draw_layout<DB: DrawingBackend>(layout: &Layout, area: &DrawingArea<DB, Shift>) -> Result<()>
where
    DB::ErrorType: 'static,
{
    let (w, h) = area.dim_in_pixel();
    let px = (w / layout.width as u32).min(h / layout.height as u32).max(1) as i32;
    let wall = RGBColor(60, 60, 70);
    let floor = RGBColor(250, 250, 250);
    let spawn = RGBColor(200, 222, 255);
    let door = RGBColor(235, 235, 200);
    let site = RGBColor(230, 170, 20);
    for cell in 0..layout.cells() {
        let (r, c) = layout.row_col(cell);
        let (x, y) = (c as i32 * px, r as i32 * px);
        let color = if layout.wall[cell] {
            wall
        } else if layout.doors.contains(&cell) {
            door
        } else if layout.spawn_cells.contains(&cell) {
            spawn
        } else {
            floor
        };
        area.draw(&Rectangle::new([(x, y), (x + px, y + px)], color.filled()))?;
        if layout.goal_sites.contains(&cell) {
            area.draw(&Circle::new((x + px / 2, y + px / 2), px / 3, site.filled()))?;
        }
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
