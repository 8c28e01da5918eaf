//! Rerun recordings of evaluation episodes: what the learner does, what it sees, what it thinks.
//!
//! Entities: `world/grid` (walls, goal, visited cells, learner, teacher as an image),
//! `world/learner` and `world/teacher` (points), `world/learner_path` and
//! `world/teacher_path` (line strips), `observation/{L,A,T,G}` (the planes as the learner sees
//! them), `policy/{up,down,left,right}`, `value`, `reward` (scalars), and `episode/summary`
//! (text) with `episode/steps_to_goal` and `episode/success` (scalars). Timelines: `step` and
//! `episode`.

use std::path::Path;

use anyhow::{Context, Result};
use burn::prelude::Device;
use rerun::{Image, LineStrips2D, Points2D, RecordingStream, RecordingStreamBuilder, Scalars, TextLog};

use crate::learner::evaluate::evaluation_actor;
use crate::learner::model::ActorCritic;
use crate::world::layout::ACTION_NAMES;
use crate::world::planes::{PLANE_TABLE, Plane};
use crate::world::{Layout, WorldConfig};

/// The rerun crate version the files are written with; the viewer of this version (or the next)
/// opens them: `pip install rerun-sdk==0.36.3 && rerun FILE.rrd`.
pub const RERUN_VERSION: &str = "0.36.3";

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RecordingSummary {
    pub episodes: usize,
    pub steps: usize,
    pub successes: usize,
}

fn centre(layout: &Layout, cell: usize) -> [f32; 2] {
    let (r, c) = layout.row_col(cell);
    [c as f32 + 0.5, r as f32 + 0.5]
}

/// The canvas as RGB: walls dark, visited cells tinted, goal gold, teacher green (where it is
/// on the board: `None` once it has left, `teacher.at_goal: vanish`), learner red.
fn grid_image(
    layout: &Layout,
    visited: &[bool],
    goal: usize,
    learner: usize,
    teacher: Option<usize>,
) -> Vec<u8> {
    let mut rgb = Vec::with_capacity(layout.cells() * 3);
    for (cell, &seen) in visited.iter().enumerate() {
        let color = if cell == learner {
            [220, 40, 40]
        } else if Some(cell) == teacher {
            [40, 170, 60]
        } else if cell == goal {
            [235, 180, 20]
        } else if layout.wall[cell] {
            [60, 60, 70]
        } else if seen {
            [255, 215, 215]
        } else {
            [250, 250, 250]
        };
        rgb.extend(color);
    }
    rgb
}

struct Logger<'a> {
    rec: RecordingStream,
    layout: &'a Layout,
}

impl Logger<'_> {
    /// The board now; `teacher_present` false once the teacher has left it (its point is
    /// cleared, its path stays).
    fn positions(
        &self,
        learner_path: &[usize],
        teacher_path: &[usize],
        teacher_present: bool,
        visited: &[bool],
        goal: usize,
    ) -> Result<()> {
        let learner = *learner_path.last().expect("a position");
        let teacher = teacher_present.then(|| *teacher_path.last().expect("a position"));
        let size = [self.layout.width as u32, self.layout.height as u32];
        self.rec.log(
            "world/grid",
            &Image::from_rgb24(grid_image(self.layout, visited, goal, learner, teacher), size),
        )?;
        self.rec.log(
            "world/learner",
            &Points2D::new([centre(self.layout, learner)])
                .with_radii([0.35])
                .with_colors([[220, 40, 40]]),
        )?;
        match teacher {
            Some(teacher) => self.rec.log(
                "world/teacher",
                &Points2D::new([centre(self.layout, teacher)])
                    .with_radii([0.3])
                    .with_colors([[40, 170, 60]]),
            )?,
            None => self.rec.log("world/teacher", &rerun::Clear::flat())?,
        }
        for (entity, path, color) in [
            ("world/learner_path", learner_path, [220, 40, 40]),
            ("world/teacher_path", teacher_path, [40, 170, 60]),
        ] {
            let strip: Vec<[f32; 2]> = path.iter().map(|&c| centre(self.layout, c)).collect();
            self.rec
                .log(entity, &LineStrips2D::new([strip]).with_colors([color]))?;
        }
        Ok(())
    }
}

/// The layout an episode recording opens on: the world with both agents' paths and the
/// episodes' summaries on the left; on the right the four observation planes side by side, the
/// policy, and value with reward.
fn episode_blueprint() -> rerun::blueprint::Blueprint {
    use rerun::blueprint::{
        Blueprint, ContainerLike, Horizontal, Spatial2DView, TextLogView, TimeSeriesView, Vertical,
    };
    let planes = PLANE_TABLE.map(|Plane { letter: name, .. }| -> ContainerLike {
        Spatial2DView::new(format!("sees {name}"))
            .with_origin(format!("observation/{name}"))
            .into()
    });
    Blueprint::new(
        Horizontal::new([
            Vertical::new([
                Spatial2DView::new("world").with_origin("world").into(),
                TextLogView::new("episodes").with_origin("episode").into(),
            ])
            .with_row_shares([3.0, 1.0])
            .into(),
            Vertical::new([
                Horizontal::new(planes).with_name("observation").into(),
                TimeSeriesView::new("policy").with_origin("policy").into(),
                TimeSeriesView::new("value and reward")
                    .with_contents(["value", "reward"])
                    .into(),
            ])
            .into(),
        ])
        .with_column_shares([1.0, 1.0]),
    )
}

/// The layout training curves open on: one plot per metric, every job of the sweep in it.
fn training_blueprint() -> rerun::blueprint::Blueprint {
    use rerun::blueprint::{Blueprint, ContainerLike, Grid, TimeSeriesView};
    let view = |group: &str, metric: &str| -> ContainerLike {
        TimeSeriesView::new(metric.replace('_', " "))
            .with_origin(format!("{group}/{metric}"))
            .into()
    };
    let mut views: Vec<_> = TRAINING_METRICS.iter().map(|m| view("training", m)).collect();
    views.extend(EVALUATION_METRICS.iter().map(|m| view("evaluation", m)));
    Blueprint::new(Grid::new(views).with_grid_columns(3))
}

/// The training curves' metrics, as entity names.
const TRAINING_METRICS: [&str; 7] = [
    "steps_to_goal",
    "success",
    "entropy",
    "policy_loss",
    "value_loss",
    "grad_norm",
    "steps_per_second",
];
const EVALUATION_METRICS: [&str; 4] = [
    "steps_to_goal_teacher_shown",
    "steps_to_goal_teacher_hidden",
    "success_teacher_shown",
    "success_teacher_hidden",
];

/// Plays `episodes` episodes of `model` (a validation copy) in `world` and writes them to
/// `path` as a rerun recording; `teacher_masked` hides the teacher from the learner.
pub fn record_episodes(
    model: &ActorCritic,
    device: &Device,
    world: &WorldConfig,
    episodes: usize,
    teacher_masked: bool,
    seed: u64,
    path: &Path,
) -> Result<RecordingSummary> {
    let rec = RecordingStreamBuilder::new("obslearn")
        .save(path)
        .with_context(|| format!("creating {}", path.display()))?;
    episode_blueprint()
        .send(&rec, rerun::blueprint::BlueprintActivation::default())
        .context("writing the recording's layout")?;
    let mut actor = evaluation_actor(model, device, world, 1, teacher_masked, seed);
    let layout = actor.env.layout.clone();
    let [_, h, w] = actor.env.obs_shape();
    let logger = Logger { rec, layout: &layout };
    let mut summary = RecordingSummary {
        episodes: 0,
        steps: 0,
        successes: 0,
    };
    let mut step: i64 = 0;
    while summary.episodes < episodes {
        let state = actor.env.envs()[0].clone();
        let goal = state.goal(&layout);
        let (mut learner_path, mut teacher_path) = (vec![state.learner], vec![state.teacher]);
        let mut visited = vec![false; layout.cells()];
        visited[state.learner] = true;
        let mut teacher_present = state.teacher_present();
        logger.rec.set_time_sequence("episode", summary.episodes as i64);
        loop {
            logger.rec.set_time_sequence("step", step);
            logger.positions(&learner_path, &teacher_path, teacher_present, &visited, goal)?;
            let obs = actor.env.observations();
            for (p, Plane { letter: name, .. }) in PLANE_TABLE.iter().enumerate() {
                let plane: Vec<u8> = obs[p * h * w..(p + 1) * h * w]
                    .iter()
                    .map(|&v| (v * 255.0) as u8)
                    .collect();
                logger.rec.log(
                    format!("observation/{name}"),
                    &Image::from_l8(plane, [w as u32, h as u32]),
                )?;
            }
            let (probs, values) = actor.act(model);
            for (a, name) in ACTION_NAMES.iter().enumerate() {
                logger
                    .rec
                    .log(format!("policy/{name}"), &Scalars::single(f64::from(probs[a])))?;
            }
            logger.rec.log("value", &Scalars::single(f64::from(values[0])))?;
            logger
                .rec
                .log("reward", &Scalars::single(f64::from(actor.env.rewards()[0])))?;
            step += 1;
            summary.steps += 1;
            if let Some(done) = actor.env.finished().first().copied() {
                learner_path.push(done.final_learner);
                teacher_path.push(done.final_teacher);
                visited[done.final_learner] = true;
                logger.rec.set_time_sequence("step", step);
                // The episode's last state is not kept once it ends: a teacher still on the
                // board before the last step is drawn where it ended.
                logger.positions(&learner_path, &teacher_path, teacher_present, &visited, goal)?;
                let outcome = if done.success {
                    "reached the goal"
                } else {
                    "was cut at the step limit"
                };
                logger.rec.log(
                    "episode/summary",
                    &TextLog::new(format!(
                        "episode {}: {outcome} after {} steps",
                        summary.episodes, done.steps
                    )),
                )?;
                logger
                    .rec
                    .log("episode/steps_to_goal", &Scalars::single(f64::from(done.steps)))?;
                logger.rec.log(
                    "episode/success",
                    &Scalars::single(if done.success { 1.0 } else { 0.0 }),
                )?;
                summary.episodes += 1;
                summary.successes += usize::from(done.success);
                break;
            }
            let now = &actor.env.envs()[0];
            learner_path.push(now.learner);
            teacher_path.push(now.teacher);
            teacher_present = now.teacher_present();
            visited[now.learner] = true;
        }
    }
    logger.rec.flush_blocking().context("flushing the recording")?;
    Ok(summary)
}

/// Reads a recording back with rerun's own decoder: rows logged per entity path.
pub fn read_recording(path: &Path) -> Result<std::collections::BTreeMap<String, usize>> {
    use rerun::external::re_log_encoding::DecoderApp;
    use rerun::log::{Chunk, LogMsg};
    let file = std::io::BufReader::new(
        std::fs::File::open(path).with_context(|| format!("opening {}", path.display()))?,
    );
    let mut rows = std::collections::BTreeMap::new();
    for msg in
        DecoderApp::decode_eager(file).with_context(|| format!("{}: not an .rrd file", path.display()))?
    {
        if let LogMsg::ArrowMsg(_, arrow) = msg.with_context(|| format!("{}: corrupted", path.display()))? {
            let chunk = Chunk::from_arrow_msg(&arrow)
                .with_context(|| format!("{}: undecodable chunk", path.display()))?;
            *rows.entry(chunk.entity_path().to_string()).or_insert(0) += chunk.num_rows();
        }
    }
    Ok(rows)
}

/// A job's training curves as rerun time series, written while it trains (and streamed to a
/// running viewer with `--connect`).
///
/// Entities `training/<metric>/<job>` and `evaluation/<metric>/<job>`, where `<job>` is the
/// job's labels (`channels=LAT memory=0 seed=1`), on the `step` timeline (the job's global
/// environment steps). Every job of a sweep logs into the recording id of the sweep, so the
/// files of all its jobs (`rerun runs/<sweep>/*/training/*.rrd`) open as one recording, the
/// jobs side by side in each metric's plot. A run resumed after a stop writes a new file
/// beside the first; the viewer joins them.
pub struct TrainingCurves {
    /// The file and, when a viewer answered, the viewer: the same messages to each. Two
    /// streams, because rerun holds a stream's messages until every sink of it has connected.
    streams: Vec<RecordingStream>,
    recording_id: String,
    /// The entity name of this job: its labels and id.
    job: String,
    /// Log a point every this many environment steps.
    every: u64,
    next: std::cell::Cell<u64>,
}

/// A point of the training curves: the last episodes and the update that ended there.
pub struct TrainingPoint {
    pub global_step: u64,
    pub recent_steps: f64,
    pub recent_success: f64,
    pub steps_per_second: f64,
    pub stats: crate::learner::optimize::UpdateStats,
}

/// What `--connect` gives when it names no address: the viewer's default on this machine.
pub const DEFAULT_VIEWER: &str = "rerun+http://127.0.0.1:9876/proxy";

/// A viewer's address, `rerun+http://HOST:PORT/proxy`, checked.
pub fn viewer_uri(url: &str) -> Result<rerun::external::re_uri::ProxyUri> {
    match url.parse::<rerun::external::re_uri::RedapUri>() {
        Ok(rerun::external::re_uri::RedapUri::Proxy(uri)) => Ok(uri),
        _ => anyhow::bail!("--connect {url}: not a viewer address like {DEFAULT_VIEWER}"),
    }
}

/// Starts a rerun viewer on this machine (the `rerun` program, `pip install
/// rerun-sdk==0.36.3`), or finds one already listening, and returns the address to connect to.
pub fn spawn_viewer() -> Result<String> {
    let viewer = rerun::spawn(&rerun::SpawnOptions::default())
        .map_err(|e| anyhow::anyhow!("--spawn: {e} (pip install rerun-sdk=={RERUN_VERSION})"))?;
    Ok(format!("rerun+http://127.0.0.1:{}/proxy", viewer.port))
}

impl TrainingCurves {
    /// A recording into `path` under `recording_id`, for the job named `job`.
    pub fn create(path: &Path, recording_id: &str, job: &str, every: u64) -> Result<Self> {
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).with_context(|| format!("creating {}", parent.display()))?;
        }
        let file = RecordingStreamBuilder::new("obslearn")
            .recording_id(recording_id)
            .save(path)
            .with_context(|| format!("creating {}", path.display()))?;
        training_blueprint()
            .send(&file, rerun::blueprint::BlueprintActivation::default())
            .with_context(|| format!("writing the layout of {}", path.display()))?;
        Ok(Self {
            streams: vec![file],
            recording_id: recording_id.to_owned(),
            job: job.to_owned(),
            every: every.max(1),
            next: std::cell::Cell::new(0),
        })
    }

    /// Streams the curves to the viewer at `url` too, if one listens there now. Rerun would
    /// hold the messages of a viewer that never answers until its queue is full and then stall
    /// the job, so the address is tried first, and an absent viewer is an error to warn of.
    pub fn connect(&mut self, url: &str) -> Result<()> {
        let uri = viewer_uri(url)?;
        let address = format!("{}:{}", uri.origin.host, uri.origin.port);
        let listening = std::net::ToSocketAddrs::to_socket_addrs(&address)
            .ok()
            .and_then(|mut found| found.next())
            .is_some_and(|socket| {
                std::net::TcpStream::connect_timeout(&socket, std::time::Duration::from_secs(2)).is_ok()
            });
        if !listening {
            anyhow::bail!("no viewer listens at {url}; the curves go to the file only");
        }
        let viewer = RecordingStreamBuilder::new("obslearn")
            .recording_id(self.recording_id.as_str())
            .connect_grpc_opts(url)
            .with_context(|| format!("connecting to {url}"))?;
        training_blueprint().send(&viewer, rerun::blueprint::BlueprintActivation::default())?;
        self.streams.push(viewer);
        Ok(())
    }

    fn scalar(&self, path: Vec<rerun::EntityPathPart>, value: f64) -> Result<()> {
        let entity = rerun::EntityPath::new(path);
        for stream in &self.streams {
            stream.log(entity.clone(), &Scalars::single(value))?;
        }
        Ok(())
    }

    fn set_step(&self, global_step: u64) {
        for stream in &self.streams {
            stream.set_time_sequence("step", global_step as i64);
        }
    }

    /// Logs `point` if `every` steps have passed since the last one.
    pub fn update(&self, point: &TrainingPoint) -> Result<()> {
        if point.global_step < self.next.get() {
            return Ok(());
        }
        self.next.set(point.global_step + self.every);
        self.set_step(point.global_step);
        let stats = &point.stats;
        let values = [
            point.recent_steps,
            point.recent_success,
            f64::from(stats.entropy),
            f64::from(stats.policy_loss),
            f64::from(stats.value_loss),
            f64::from(stats.grad_norm),
            point.steps_per_second,
        ];
        for (metric, value) in TRAINING_METRICS.iter().zip(values) {
            self.scalar(
                vec!["training".into(), (*metric).into(), self.job.as_str().into()],
                value,
            )?;
        }
        Ok(())
    }

    /// Logs an evaluation's result (teacher shown, or hidden) on `level`: each level its own
    /// series, so that a transfer stage evaluated at the step of the stage before does not
    /// overwrite that stage's last evaluation.
    pub fn evaluation(
        &self,
        global_step: u64,
        level: &str,
        teacher_shown: bool,
        (mean_steps, success): (f64, f64),
    ) -> Result<()> {
        self.set_step(global_step);
        let condition = if teacher_shown { "shown" } else { "hidden" };
        for (metric, value) in [("steps_to_goal", mean_steps), ("success", success)] {
            self.scalar(
                vec![
                    "evaluation".into(),
                    format!("{metric}_teacher_{condition}").into(),
                    self.job.as_str().into(),
                    format!("level {level}").into(),
                ],
                value,
            )?;
        }
        Ok(())
    }

    /// Writes what is buffered: the file in full; a viewer for at most a few seconds.
    pub fn finish(self) -> Result<()> {
        let mut streams = self.streams.into_iter();
        if let Some(file) = streams.next() {
            file.flush_blocking()?;
        }
        for viewer in streams {
            viewer.flush_with_timeout(std::time::Duration::from_secs(5))?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A teacher that has left the board (`teacher.at_goal: vanish`) is not drawn.
    #[test]
    fn a_teacher_off_the_board_is_not_drawn() {
        let layout = Layout::new(crate::world::Level::L1);
        let visited = vec![false; layout.cells()];
        let (goal, learner) = (layout.goal_sites[0], layout.spawn_cells[0]);
        let teacher = layout.spawn_cells[1];
        let green = |rgb: &[u8]| rgb.chunks(3).filter(|p| *p == [40, 170, 60]).count();
        assert_eq!(
            green(&grid_image(&layout, &visited, goal, learner, Some(teacher))),
            1
        );
        assert_eq!(green(&grid_image(&layout, &visited, goal, learner, None)), 0);
    }
}
