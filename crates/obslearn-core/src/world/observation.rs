//! Observation planes L (walls), A (learner), T (teacher), G (goal), one-hot, in that order.
//!
//! A channel variant zeroes the planes it hides, so every variant has the same shape.

use super::config::{View, WorldConfig};
use super::env::Env;
use super::layout::Layout;
use super::planes::{GOAL, LEARNER, PLANE_TABLE, PLANES, Plane, TEACHER, WALLS};

/// Shape `[planes, height, width]` of one observation.
pub fn shape(config: &WorldConfig, layout: &Layout) -> [usize; 3] {
    match config.view {
        View::Global => [PLANES, layout.height, layout.width],
        View::Local => {
            let side = 2 * config.local_radius + 1;
            [PLANES, side, side]
        }
    }
}

/// Where each one-hot plane currently has its 1 in an environment's global observation, so
/// a step only clears and sets the cells that moved.
#[derive(Clone, Copy, Debug, Default)]
pub struct Shown {
    cells: [Option<usize>; PLANES],
}

/// Writes observations into slices of the batch buffer.
#[derive(Clone, Debug)]
pub struct ObservationWriter {
    view: View,
    radius: usize,
    /// `Channels::shows` of each plane, looked up once: read at every step.
    shown_planes: [bool; PLANES],
    plane_len: usize,
}

impl ObservationWriter {
    pub fn new(config: &WorldConfig, layout: &Layout) -> Self {
        let [_, h, w] = shape(config, layout);
        Self {
            view: config.view,
            radius: config.local_radius,
            shown_planes: std::array::from_fn(|plane| config.channels.shows(plane)),
            plane_len: h * w,
        }
    }

    pub fn len(&self) -> usize {
        PLANES * self.plane_len
    }

    pub fn is_empty(&self) -> bool {
        self.plane_len == 0
    }

    /// The cell each plane should show now (`None`: hidden by the variant or by masking).
    fn targets(&self, layout: &Layout, env: &Env) -> [Option<usize>; PLANES] {
        let shown = &self.shown_planes;
        [
            None, // walls are written once, see `write_full`
            shown[LEARNER].then_some(env.learner),
            (shown[TEACHER] && !env.teacher_masked && env.teacher_present()).then_some(env.teacher),
            shown[GOAL].then(|| env.goal(layout)),
        ]
    }

    /// Writes the whole observation of `env` (after construction).
    pub fn write_full(&self, layout: &Layout, env: &Env, obs: &mut [f32], shown: &mut Shown) {
        obs.fill(0.0);
        *shown = Shown::default();
        if self.view == View::Global && self.shown_planes[WALLS] {
            for (o, &w) in obs[..self.plane_len].iter_mut().zip(&layout.wall) {
                *o = f32::from(u8::from(w));
            }
        }
        self.update(layout, env, obs, shown);
    }

    /// Brings `obs` up to date with `env`: in the global view only the moved one-hot cells are
    /// touched; the local window is rewritten (it moves with the learner).
    #[inline]
    pub fn update(&self, layout: &Layout, env: &Env, obs: &mut [f32], shown: &mut Shown) {
        match self.view {
            View::Global => {
                for (plane, target) in self.targets(layout, env).into_iter().enumerate().skip(1) {
                    let current = &mut shown.cells[plane];
                    if *current != target {
                        if let Some(c) = *current {
                            obs[plane * self.plane_len + c] = 0.0;
                        }
                        if let Some(c) = target {
                            obs[plane * self.plane_len + c] = 1.0;
                        }
                        *current = target;
                    }
                }
            }
            View::Local => self.write_local(layout, env, obs),
        }
    }

    fn write_local(&self, layout: &Layout, env: &Env, obs: &mut [f32]) {
        let targets = self.targets(layout, env);
        let side = 2 * self.radius + 1;
        let (lr, lc) = layout.row_col(env.learner);
        let (top, left) = (
            lr as isize - self.radius as isize,
            lc as isize - self.radius as isize,
        );
        let (walls, rest) = obs.split_at_mut(self.plane_len);
        rest.fill(0.0);
        for wr in 0..side {
            let r = top + wr as isize;
            for wc in 0..side {
                let c = left + wc as isize;
                let inside = r >= 0 && c >= 0 && (r as usize) < layout.height && (c as usize) < layout.width;
                let cell = inside.then(|| r as usize * layout.width + c as usize);
                let i = wr * side + wc;
                let wall = self.shown_planes[WALLS] && cell.is_none_or(|cell| layout.wall[cell]);
                walls[i] = f32::from(u8::from(wall));
                if let Some(cell) = cell {
                    for plane in [LEARNER, TEACHER, GOAL] {
                        if targets[plane] == Some(cell) {
                            rest[(plane - 1) * self.plane_len + i] = 1.0;
                        }
                    }
                }
            }
        }
    }

    /// An observation as text, one block per plane (for `obslearn world show`).
    pub fn to_text(&self, obs: &[f32], side_w: usize) -> String {
        let mut out = String::new();
        for (plane, Plane { letter, name }) in PLANE_TABLE.iter().enumerate() {
            let hidden = !self.shown_planes[plane];
            out.push_str(&format!(
                "plane {letter} ({name}){}\n",
                if hidden { " — hidden by the variant" } else { "" }
            ));
            for row in obs[plane * self.plane_len..(plane + 1) * self.plane_len].chunks(side_w) {
                out.extend(row.iter().map(|&v| if v > 0.5 { '1' } else { '.' }));
                out.push('\n');
            }
        }
        out
    }
}
