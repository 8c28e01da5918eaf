//! `obslearn bench`: throughput figures, medians of repeated runs.

use std::path::Path;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use crate::learner::{FastPath, LearnerConfig, Numerics};
use crate::values::{at_least_one, positive_seconds, seconds_duration};
use crate::world::{BatchEnv, Channels, Level, Rng, View, WorldConfig};

pub fn median(mut xs: Vec<f64>) -> f64 {
    xs.sort_by(f64::total_cmp);
    let n = xs.len();
    if n % 2 == 1 {
        xs[n / 2]
    } else {
        (xs[n / 2 - 1] + xs[n / 2]) / 2.0
    }
}

/// Environment steps per second (observations included) of one batch on one thread.
pub fn world_steps_per_second(config: &WorldConfig, batch: usize, steps: usize, runs: usize) -> f64 {
    let mut env = BatchEnv::new(config.clone(), batch, 1);
    let mut rng = Rng::new(2);
    let mut actions = vec![0usize; batch];
    let rates = (0..runs)
        .map(|_| {
            let start = Instant::now();
            let mut checksum = 0.0f32;
            for _ in 0..steps {
                for a in actions.iter_mut() {
                    *a = (rng.next_u64() & 3) as usize;
                }
                env.step(&actions);
                checksum += env.observations()[0];
            }
            std::hint::black_box(checksum);
            (steps * batch) as f64 / start.elapsed().as_secs_f64()
        })
        .collect();
    median(rates)
}

/// Distinct wall planes (so at most the distinct learner cells) among the observations of each
/// of `unrolls` unrolls of `t_max` steps of a batch of environments, `step` moving the batch
/// on: how much a trunk computed once per learner cell could reuse in the local view (#23's
/// hint).
fn distinct_windows(
    unrolls: usize,
    t_max: usize,
    mut env: impl FnMut() -> Vec<f32>,
    image_len: usize,
) -> Vec<usize> {
    let plane_len = image_len / crate::world::planes::PLANES;
    (0..unrolls)
        .map(|_| {
            let mut seen = std::collections::HashSet::new();
            for _ in 0..t_max {
                for image in env().chunks(image_len) {
                    let walls: Vec<u8> = image[..plane_len].iter().map(|&x| x as u8).collect();
                    seen.insert(walls);
                }
            }
            seen.len()
        })
        .collect()
}

/// `distinct_windows` of `envs` environments under random actions.
pub fn distinct_windows_per_unroll(
    config: &WorldConfig,
    envs: usize,
    t_max: usize,
    unrolls: usize,
) -> Vec<usize> {
    let mut env = BatchEnv::new(config.clone(), envs, 3);
    let mut rng = Rng::new(4);
    let mut actions = vec![0usize; envs];
    let image_len: usize = env.obs_shape().iter().product();
    let step = || {
        let observations = env.observations().to_vec();
        for a in actions.iter_mut() {
            *a = (rng.next_u64() & 3) as usize;
        }
        env.step(&actions);
        observations
    };
    distinct_windows(unrolls, t_max, step, image_len)
}

/// `distinct_windows` of `envs` environments acting with `model`'s policy (a trained learner
/// moves on where a random one stays near its spawn), on `world`.
fn distinct_windows_under_policy(
    model: &crate::learner::model::ActorCritic,
    device: &burn::prelude::Device,
    world: &WorldConfig,
    (envs, t_max, unrolls): (usize, usize, usize),
) -> Vec<usize> {
    let mut actor = crate::learner::evaluate::evaluation_actor(model, device, world, envs, false, 5);
    let image_len: usize = actor.env.obs_shape().iter().product();
    let step = || {
        let observations = actor.env.observations().to_vec();
        actor.act(model);
        observations
    };
    distinct_windows(unrolls, t_max, step, image_len)
}

/// `bench world --policy DIR`: distinct windows per unroll under the policy of the checkpoint
/// in `dir`, beside random actions, at the default batch and at t_max and 4 x t_max.
pub fn bench_windows(dir: &Path, world: &WorldConfig) -> anyhow::Result<()> {
    let (config, obs_shape) = crate::learner::checkpoint::saved_learner(dir)?;
    let world_shape = BatchEnv::new(world.clone(), 1, 0).obs_shape();
    if world_shape != obs_shape {
        anyhow::bail!(
            "{} holds a network for observations {obs_shape:?}; level {} gives {world_shape:?}",
            dir.display(),
            world.level
        );
    }
    let device = burn::prelude::Device::flex();
    let model = crate::learner::checkpoint::load(dir, config, obs_shape, device.clone())?.acting_model();
    let defaults = crate::learner::LearnerConfig::default();
    let envs = defaults.num_envs;
    for steps in [defaults.t_max, 4 * defaults.t_max] {
        let trained = distinct_windows_under_policy(&model, &device, world, (envs, steps, 200));
        let random = distinct_windows_per_unroll(world, envs, steps, 200);
        let m = |xs: Vec<usize>| median(xs.into_iter().map(|n| n as f64).collect());
        println!(
            "local view, level {}, {}: distinct learner windows per unroll of {envs} envs x {steps} steps (200 unrolls, medians): {:.0} of {} under the policy of {}, {:.0} under random actions",
            world.level,
            world.channels,
            m(trained),
            envs * steps,
            dir.display(),
            m(random),
        );
    }
    Ok(())
}

/// `obslearn bench world`: the default levels and views, or each of `levels` in both views.
pub fn bench_world(batch: usize, runs: usize, levels: &[Level]) {
    println!("world throughput, batch {batch}, one thread, median of {runs} runs (random actions):");
    println!("{:<8} {:<7} {:<6} {:>16}", "level", "view", "vars", "env-steps/s");
    let rows: Vec<(Level, View)> = if levels.is_empty() {
        vec![
            (Level::L1, View::Global),
            (Level::L3, View::Global),
            (Level::L3, View::Local),
            (Level::ROOMS9, View::Local),
        ]
    } else {
        in_both_views(levels)
    };
    for (level, view) in rows {
        let config = WorldConfig::new(level, view, Channels::LAGT);
        let rate = world_steps_per_second(&config, batch, 20_000, runs);
        println!(
            "{:<8} {:<7} {:<6} {:>16.0}",
            level.to_string(),
            format!("{view:?}").to_lowercase(),
            "LAGT",
            rate
        );
    }
    let defaults = crate::learner::LearnerConfig::default();
    let window_levels = if levels.is_empty() {
        vec![Level::L3, Level::ROOMS9]
    } else {
        levels.to_vec()
    };
    for level in window_levels {
        let config = WorldConfig::new(level, View::Local, Channels::LAGT);
        let (envs, t_max) = (defaults.num_envs, defaults.t_max);
        for steps in [t_max, 4 * t_max] {
            let distinct = distinct_windows_per_unroll(&config, envs, steps, 200);
            let median = median(distinct.iter().map(|&n| n as f64).collect());
            println!(
                "local view, level {level}: distinct learner windows per unroll of {envs} envs x {steps} steps (random actions, 200 unrolls): median {median:.0} of {}",
                envs * steps
            );
        }
    }
}

/// Training throughput (acting and learning, end to end) of one configuration.
pub fn train_steps_per_second(
    world: &WorldConfig,
    learner: &crate::learner::LearnerConfig,
    steps: u64,
    runs: usize,
) -> anyhow::Result<f64> {
    use crate::learner::{Agent, StageSpec, backend, train_stage};
    let device = backend::device(crate::learner::Backend::Flex)?;
    let obs_shape = BatchEnv::new(world.clone(), 1, 0).obs_shape();
    let mut rates = Vec::with_capacity(runs);
    for run in 0..runs {
        let mut agent = Agent::new(learner.clone(), obs_shape, device.clone(), run as u64);
        let stage = StageSpec {
            world: world.clone(),
            steps,
            masking: Vec::new(),
            seed: run as u64,
        };
        let start = Instant::now();
        train_stage(&mut agent, &stage, None, &mut |_| true)?;
        rates.push(agent.global_step as f64 / start.elapsed().as_secs_f64());
    }
    Ok(median(rates))
}

/// Median seconds of `f` over `runs` calls, after one warm-up call.
fn median_seconds(runs: usize, mut f: impl FnMut()) -> f64 {
    f();
    median(
        (0..runs)
            .map(|_| {
                let start = Instant::now();
                f();
                start.elapsed().as_secs_f64()
            })
            .collect(),
    )
}

/// `obslearn bench conv`: the network's convolutions on global level 1 observations, as burn's
/// `Conv2d` on the whole batch (what the model used before) and as the model runs them
/// (`ActorCritic::convolutions`), on the acting batch and on one unroll; then the whole trunk,
/// layer by layer (`dense_trunk`) and from where observations differ (`sparse_trunk`).
pub fn bench_conv(runs: usize) -> anyhow::Result<()> {
    use burn::nn::PaddingConfig2d;
    use burn::nn::conv::Conv2dConfig;
    use burn::prelude::*;
    use burn::tensor::activation::relu;

    use crate::learner::model::ActorCritic;

    crate::learner::backend::set_threads(1)?;
    let config = crate::learner::LearnerConfig::default();
    let (name, world) = &bench_worlds(&[])[0];
    let [planes, h, w] = BatchEnv::new(world.clone(), 1, 0).obs_shape();
    let net = &config.network;
    let device = Device::flex().autodiff();
    let model = ActorCritic::new(&config, [planes, h, w], &device);
    let conv = |channels: [usize; 2], stride: usize| {
        Conv2dConfig::new(channels, [3, 3])
            .with_stride([stride, stride])
            .with_padding(PaddingConfig2d::Explicit(1, 1, 1, 1))
            .init(&device)
    };
    let conv1 = conv([planes, net.conv1_channels], 1);
    let conv2 = conv([net.conv1_channels, net.conv2_channels], net.conv2_stride);
    let burn_convs = |obs: Tensor<4>| relu(conv2.forward(relu(conv1.forward(obs)))).flatten::<2>(1, 3);
    // Acting runs without autodiff, the update with it.
    let (acting_model, acting_conv1, acting_conv2) = (model.valid(), conv1.valid(), conv2.valid());
    let acting_burn_convs =
        |obs: Tensor<4>| relu(acting_conv2.forward(relu(acting_conv1.forward(obs)))).flatten::<2>(1, 3);

    println!(
        "convolutions of the network ({name}, {planes}x{h}x{w}), one thread, median of {runs} runs, ms:"
    );
    let header =
        |theirs: &str, ours: &str| println!("{:<28} {theirs:>10} {ours:>10} {:>8}", "batch", "speed-up");
    let row = |label: String, ours: f64, theirs: f64| {
        println!(
            "{label:<28} {:>10.2} {:>10.2} {:>7.2}x",
            theirs * 1e3,
            ours * 1e3,
            theirs / ours
        );
    };
    let forward = |f: &dyn Fn() -> Tensor<2>| {
        median_seconds(runs, || {
            let _ = f().sum().into_scalar::<f32>();
        })
    };
    let backward = |f: &dyn Fn() -> Tensor<2>| {
        median_seconds(runs, || {
            let _ = f().sum().backward();
        })
    };
    let batches = [
        ("acting", config.num_envs),
        ("unroll", config.num_envs * config.t_max),
    ];
    header("Conv2d", "Conv3x3");
    for (what, batch) in batches {
        // Observations as the world writes them; burn's Conv2d reads them as one tensor.
        let mut rng = Rng::new(batch as u64);
        let observations: Vec<f32> = (0..batch * planes * h * w).map(|_| rng.unit() as f32).collect();
        let tensor = |device: &Device| {
            Tensor::<4>::from_data(
                TensorData::new(observations.clone(), [batch, planes, h, w]),
                device,
            )
        };
        row(
            format!("{what} {batch}, forward"),
            forward(&|| acting_model.convolutions(&observations)),
            forward(&|| acting_burn_convs(tensor(&Device::flex()))),
        );
        row(
            format!("{what} {batch}, forward+backward"),
            backward(&|| model.convolutions(&observations)),
            backward(&|| burn_convs(tensor(&device))),
        );
    }

    // The whole trunk, layer by layer and sparse, on observations the world wrote (the
    // environments of the unroll after some random moves, so the agents are spread out).
    println!("the trunk up to the fc's activation, world observations, ms:");
    header("dense", "sparse");
    let mut env = BatchEnv::new(world.clone(), config.num_envs, 1);
    let mut rng = Rng::new(2);
    let mut observations = Vec::new();
    for _ in 0..2 * config.t_max {
        let actions: Vec<usize> = (0..env.len()).map(|_| rng.below(crate::world::ACTIONS)).collect();
        env.step(&actions);
        observations.extend_from_slice(env.observations());
    }
    let image_len = planes * h * w;
    for (what, batch) in batches {
        let observations = &observations[observations.len() - batch * image_len..];
        row(
            format!("{what} {batch}, forward"),
            forward(&|| acting_model.sparse_trunk(observations)),
            forward(&|| acting_model.dense_trunk(observations)),
        );
        // Acting keeps the reference pass across an unroll's steps (`TrunkCache`).
        let cache = std::cell::RefCell::new(crate::learner::flex_ops::TrunkCache::default());
        row(
            format!("{what} {batch}, fwd, reference kept"),
            forward(&|| acting_model.features_cached(observations, true, &mut cache.borrow_mut())),
            forward(&|| relu(acting_model.dense_trunk(observations))),
        );
        row(
            format!("{what} {batch}, forward+backward"),
            backward(&|| model.sparse_trunk(observations)),
            backward(&|| model.dense_trunk(observations)),
        );
    }
    Ok(())
}

/// What `obslearn bench train` measures: its command line.
#[derive(Clone, Debug, clap::Args)]
pub struct TrainBench {
    /// CPU threads of each job's backend.
    #[arg(long, default_value_t = 2, value_parser = at_least_one)]
    pub threads: usize,
    #[arg(long, default_value_t = 3, value_parser = at_least_one)]
    pub runs: usize,
    /// Environment steps per run.
    #[arg(long, default_value_t = 25_600, value_parser = clap::value_parser!(u64).range(1..))]
    pub steps: u64,
    /// Environments stepped together (A2C's batch; one update per `t_max` steps of all of them).
    #[arg(long, default_value_t = LearnerConfig::default().num_envs, value_parser = at_least_one)]
    pub num_envs: usize,
    /// Run this many benchmark processes at once and add up their figures: the throughput of
    /// a sweep running that many jobs (e.g. `--jobs 2 --threads 1` on a 2-core machine).
    #[arg(long, default_value_t = 1, value_parser = at_least_one)]
    pub jobs: usize,
    /// Also run the PyTorch baseline (benches/pytorch_baseline.py, needs `pip install torch`)
    /// with the same shapes, jobs and threads, and print the ratio.
    #[arg(long)]
    pub vs_pytorch: bool,
    /// The Python that has torch, for --vs-pytorch.
    #[arg(long, default_value = "python3")]
    pub python: String,
    /// Print JSON rows instead of the table.
    #[arg(long, hide = true)]
    pub json: bool,
    /// `auto`: the network's fast path where it pays (the sparse trunk on the global view);
    /// `off`: the dense trunk everywhere, framework against framework.
    #[arg(long, value_enum, default_value_t = FastPath::Auto)]
    pub fast_path: FastPath,
    /// With --vs-pytorch: run one obslearn job and one PyTorch job at the same time, one
    /// thread each (one per core on 2 cores), for --seconds, --runs rounds per row, and
    /// quote the median of the rounds' ratios. Both then see the machine of the same
    /// moment, which on a shared or virtual machine speeds up and slows down by up to half
    /// from minute to minute; timed one after the other they do not. This is the sweep
    /// layout (two one-thread jobs at once) with the other framework as the neighbour.
    #[arg(
        long,
        group = "rounds",
        requires = "vs_pytorch",
        conflicts_with_all = ["jobs", "threads", "steps", "json"]
    )]
    pub side_by_side: bool,
    /// The length of a --side-by-side round (each side first sets up and takes two
    /// updates untimed).
    #[arg(long, default_value_t = 5.0, value_parser = positive_seconds, requires = "rounds")]
    pub seconds: f64,
    /// With --side-by-side: how long, in seconds, a side may take to set up and say it is
    /// ready, and, once the round has begun, to report past --seconds. A side that takes
    /// longer is stopped, and the benchmark fails naming it.
    #[arg(long, default_value = "300", value_parser = seconds_duration, requires = "side_by_side")]
    pub side_timeout: std::time::Duration,
    /// One side of a --side-by-side round: `WORLD:MEMORY`.
    #[arg(long, hide = true, group = "rounds")]
    pub synced_row: Option<String>,
    /// Measure this level in both views instead of global level 1 and local level 3: a
    /// built-in level or a map (`corridor` for levels/corridor.txt, or a path). Repeat it to
    /// compare levels in one run, e.g. `--level 3 --level level3` (a map drawing level 3).
    #[arg(long, conflicts_with_all = ["side_by_side", "synced_row"])]
    pub level: Vec<Level>,
    /// The training arithmetic [native]. Repeat it to measure each in turn at every row, e.g.
    /// `--numerics native --numerics portable` (docs/numerics.md).
    #[arg(long, value_enum, conflicts_with_all = ["side_by_side", "synced_row", "vs_pytorch"])]
    pub numerics: Vec<Numerics>,
}

impl TrainBench {
    /// The Python that runs the PyTorch baseline, where it is asked for.
    fn pytorch(&self) -> Option<&str> {
        self.vs_pytorch.then_some(self.python.as_str())
    }
}

/// One measured configuration of `bench train`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainRow {
    pub world: String,
    pub memory: usize,
    pub steps_per_second: f64,
}

/// The worlds `bench train` measures: global view level 1 and local view level 3, or each
/// of `levels` in both views.
fn bench_worlds(levels: &[Level]) -> Vec<(String, WorldConfig)> {
    if levels.is_empty() {
        return vec![
            (
                "global-l1".into(),
                WorldConfig::new(Level::L1, View::Global, Channels::LAGT),
            ),
            (
                "local".into(),
                WorldConfig::new(Level::L3, View::Local, Channels::LAGT),
            ),
        ];
    }
    in_both_views(levels)
        .into_iter()
        .map(|(level, view)| {
            let name = format!("{}-{level}", format!("{view:?}").to_lowercase());
            (name, WorldConfig::new(level, view, Channels::LAGT))
        })
        .collect()
}

/// Each of `levels` on the global view, then on the local view.
fn in_both_views(levels: &[Level]) -> Vec<(Level, View)> {
    levels
        .iter()
        .flat_map(|&level| [(level, View::Global), (level, View::Local)])
        .collect()
}

const BENCH_MEMORIES: [usize; 2] = [0, 32];

/// The learner of a row: the defaults, with this memory and numerics and the bench's batch and
/// fast path.
fn bench_learner(bench: &TrainBench, memory: usize, numerics: Numerics) -> crate::learner::LearnerConfig {
    let defaults = crate::learner::LearnerConfig::default();
    crate::learner::LearnerConfig {
        memory,
        numerics,
        num_envs: bench.num_envs,
        network: crate::learner::NetworkConfig {
            fast_path: bench.fast_path,
            ..defaults.network.clone()
        },
        ..defaults
    }
}

/// obslearn's rows, measured in this process.
fn obslearn_rows(bench: &TrainBench) -> anyhow::Result<Vec<TrainRow>> {
    crate::learner::backend::set_threads(bench.threads)?;
    let numerics = match &bench.numerics[..] {
        [] => vec![Numerics::Native],
        given => given.to_vec(),
    };
    let mut rows = Vec::new();
    for (name, world) in bench_worlds(&bench.level) {
        for memory in BENCH_MEMORIES {
            for &numerics in &numerics {
                let world_name = match bench.numerics.len() {
                    0 => name.clone(),
                    _ => format!("{name} {}", format!("{numerics:?}").to_lowercase()),
                };
                rows.push(TrainRow {
                    world: world_name,
                    memory,
                    steps_per_second: train_steps_per_second(
                        &world,
                        &bench_learner(bench, memory, numerics),
                        bench.steps,
                        bench.runs,
                    )?,
                });
            }
        }
    }
    Ok(rows)
}

/// The PyTorch baseline with these arguments, the unroll being the learner's default.
fn pytorch_command(python: &str, args: impl IntoIterator<Item = String>) -> std::process::Command {
    // Carried inside the binary, so it runs from any directory and after the source tree moves.
    let script = include_str!("../benches/pytorch_baseline.py");
    let mut command = std::process::Command::new(python);
    command
        .args(["-c", script])
        .arg(format!(
            "--t-max={}",
            crate::learner::LearnerConfig::default().t_max
        ))
        .args(args);
    command
}

/// The baseline's `--shape` of a world: its name and observation planes, height and width.
fn shape_arg(name: &str, world: &WorldConfig) -> String {
    let [p, h, w] = BatchEnv::new(world.clone(), 1, 0).obs_shape();
    format!("--shape={name}:{p}:{h}:{w}")
}

/// The PyTorch baseline's command line for every row, the same batch, threads and runs.
fn pytorch_rows_command(bench: &TrainBench, python: &str) -> std::process::Command {
    let mut args = vec![
        format!("--threads={}", bench.threads),
        format!("--runs={}", bench.runs),
        format!("--steps={}", bench.steps),
        format!("--batch={}", bench.num_envs),
    ];
    args.extend(
        bench_worlds(&bench.level)
            .iter()
            .map(|(name, world)| shape_arg(name, world)),
    );
    args.extend(BENCH_MEMORIES.map(|memory| format!("--memory={memory}")));
    pytorch_command(python, args)
}

/// The bench's fast path as a flag for the child processes.
fn fast_path_arg(bench: &TrainBench) -> String {
    let name = clap::ValueEnum::to_possible_value(&bench.fast_path).expect("a named value");
    format!("--fast-path={}", name.get_name())
}

/// This benchmark again as a child process that prints JSON rows.
fn obslearn_command(bench: &TrainBench) -> anyhow::Result<std::process::Command> {
    let mut command = std::process::Command::new(std::env::current_exe()?);
    command.args(["bench", "train", "--json", "--jobs=1"]).args([
        format!("--threads={}", bench.threads),
        format!("--runs={}", bench.runs),
        format!("--steps={}", bench.steps),
        format!("--num-envs={}", bench.num_envs),
        fast_path_arg(bench),
    ]);
    Ok(command)
}

/// Runs `jobs` copies of `command` at once and adds up their rows.
fn concurrent_rows(
    mut command: impl FnMut() -> std::process::Command,
    jobs: usize,
) -> anyhow::Result<Vec<TrainRow>> {
    use anyhow::Context;
    let children = (0..jobs)
        .map(|_| {
            let mut c = command();
            let program = c.get_program().to_string_lossy().into_owned();
            c.stdout(std::process::Stdio::piped())
                .spawn()
                .with_context(|| format!("could not start `{program}`"))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut total: Vec<TrainRow> = Vec::new();
    for child in children {
        let output = child.wait_with_output()?;
        if !output.status.success() {
            anyhow::bail!("a benchmark process failed ({})", output.status);
        }
        let rows = String::from_utf8_lossy(&output.stdout)
            .lines()
            .map(serde_json::from_str::<TrainRow>)
            .collect::<Result<Vec<_>, _>>()
            .context("unreadable benchmark output")?;
        if total.is_empty() {
            total = rows;
        } else {
            for (sum, row) in total.iter_mut().zip(rows) {
                sum.steps_per_second += row.steps_per_second;
            }
        }
    }
    Ok(total)
}

/// What every table's heading says about the rows.
fn describe(bench: &TrainBench) -> String {
    format!(
        "A2C, {} envs, t_max {}, flex backend, {}",
        bench.num_envs,
        crate::learner::LearnerConfig::default().t_max,
        match bench.fast_path {
            crate::learner::FastPath::Auto => "fast path where it pays",
            crate::learner::FastPath::Off => "fast path off: the dense trunk everywhere",
        },
    )
}

/// `obslearn bench train`: FF and LSTM-32, global level 1 and local view level 3, optionally
/// against the PyTorch baseline measured in the same run.
pub fn bench_train(bench: &TrainBench) -> anyhow::Result<()> {
    if let Some(row) = &bench.synced_row {
        return synced_row(bench, row);
    }
    if bench.side_by_side {
        let Some(python) = bench.pytorch() else {
            anyhow::bail!("side by side needs the PyTorch baseline (--vs-pytorch)");
        };
        return side_by_side(bench, python);
    }
    if !bench.level.is_empty() && bench.jobs > 1 {
        anyhow::bail!("--level measures one job at a time; leave out --jobs");
    }
    if !bench.numerics.is_empty() && bench.jobs > 1 {
        anyhow::bail!("--numerics measures one job at a time; leave out --jobs");
    }
    let ours = if bench.jobs == 1 {
        obslearn_rows(bench)?
    } else {
        concurrent_rows(|| obslearn_command(bench).expect("own executable"), bench.jobs)?
    };
    if bench.json {
        for row in &ours {
            println!("{}", serde_json::to_string(row)?);
        }
        return Ok(());
    }
    let theirs = match bench.pytorch() {
        Some(python) => Some(concurrent_rows(
            || pytorch_rows_command(bench, python),
            bench.jobs,
        )?),
        None => None,
    };
    println!(
        "training throughput ({}), env-steps/s: {} job(s) at once, {} thread(s) each, median of {} runs of {} steps{}",
        describe(bench),
        bench.jobs,
        bench.threads,
        bench.runs,
        bench.steps,
        if bench.jobs > 1 {
            ", summed over the jobs"
        } else {
            ""
        }
    );
    print!("{:<12} {:>8} {:>12}", "world", "memory", "obslearn");
    if theirs.is_some() {
        print!(" {:>12} {:>8}", "pytorch", "ratio");
    }
    println!();
    for row in &ours {
        print!(
            "{:<12} {:>8} {:>12.0}",
            row.world, row.memory, row.steps_per_second
        );
        let baseline = theirs.as_ref().and_then(|theirs| {
            theirs
                .iter()
                .find(|t| t.world == row.world && t.memory == row.memory)
        });
        if let Some(baseline) = baseline {
            let rate = baseline.steps_per_second;
            print!(" {rate:>12.0} {:>7.2}x", row.steps_per_second / rate);
        }
        println!();
    }
    Ok(())
}

/// `--side-by-side`: per row, `runs` rounds in which one obslearn job and one PyTorch job train
/// at the same time, so that both see the machine of the same moment; a round's ratio is
/// obslearn's rate over PyTorch's in the same seconds, and the table gives the rounds' median.
fn side_by_side(bench: &TrainBench, python: &str) -> anyhow::Result<()> {
    println!(
        "training throughput ({}), side by side: one obslearn job and one PyTorch job at the same time, one thread each, {} rounds of {} s per row; env-steps/s per job, medians of the rounds; ratio: the median of the rounds' ratios, and their range",
        describe(bench),
        bench.runs,
        bench.seconds
    );
    println!(
        "{:<12} {:>8} {:>12} {:>12} {:>8} {:>14}",
        "world", "memory", "obslearn", "pytorch", "ratio", "range"
    );
    for (name, world) in bench_worlds(&[]) {
        for memory in BENCH_MEMORIES {
            let (mut ours, mut theirs, mut ratios) = (Vec::new(), Vec::new(), Vec::new());
            for _ in 0..bench.runs {
                let mut obslearn = std::process::Command::new(std::env::current_exe()?);
                obslearn.args(["bench", "train"]).args([
                    format!("--synced-row={name}:{memory}"),
                    format!("--seconds={}", bench.seconds),
                    format!("--num-envs={}", bench.num_envs),
                    fast_path_arg(bench),
                ]);
                let pytorch = pytorch_command(
                    python,
                    [
                        "--threads=1".to_string(),
                        "--runs=1".into(),
                        "--synced".into(),
                        format!("--seconds={}", bench.seconds),
                        format!("--batch={}", bench.num_envs),
                        shape_arg(&name, &world),
                        format!("--memory={memory}"),
                    ],
                );
                let [mine, baseline] = synced_round([obslearn, pytorch], bench.seconds, bench.side_timeout)?;
                for row in [&mine, &baseline] {
                    if row.world != name || row.memory != memory {
                        anyhow::bail!(
                            "asked for {name} memory {memory}, a side measured {} memory {}",
                            row.world,
                            row.memory
                        );
                    }
                }
                ours.push(mine.steps_per_second);
                theirs.push(baseline.steps_per_second);
                ratios.push(mine.steps_per_second / baseline.steps_per_second);
            }
            let lowest = ratios.iter().copied().reduce(f64::min).expect("a round");
            let highest = ratios.iter().copied().reduce(f64::max).expect("a round");
            println!(
                "{name:<12} {memory:>8} {:>12.0} {:>12.0} {:>7.2}x {:>14}",
                median(ours),
                median(theirs),
                median(ratios),
                format!("{lowest:.2}-{highest:.2}x"),
            );
        }
    }
    Ok(())
}

/// Starts both commands, waits until each prints `ready` (set up and warmed up), tells both
/// to go at once with a line on their stdin, and reads the JSON row each prints when done.
/// A side that exits early stops the round with its messages; one that is not ready within
/// `timeout`, or has not reported `timeout` past the round's `seconds`, is stopped, and so is
/// the round.
fn synced_round(
    commands: [std::process::Command; 2],
    seconds: f64,
    timeout: std::time::Duration,
) -> anyhow::Result<[TrainRow; 2]> {
    use anyhow::Context;
    use std::io::{BufRead, BufReader, Read, Write};
    use std::process::{Child, Stdio};
    use std::sync::mpsc::{Receiver, RecvTimeoutError, channel};
    /// Stops whatever is still running when a round ends early, so no side outlives an error.
    struct Sides(Vec<Child>);
    impl Drop for Sides {
        fn drop(&mut self) {
            for child in &mut self.0 {
                let _ = child.kill();
                let _ = child.wait();
            }
        }
    }
    /// A side's output, read on a thread of its own so that waiting for it can time out: its
    /// first line, then the rest. The thread ends when the side's output closes.
    fn read_aside(output: std::process::ChildStdout) -> Receiver<std::io::Result<String>> {
        let (send, receive) = channel();
        std::thread::spawn(move || {
            let mut output = BufReader::new(output);
            let mut first = String::new();
            let first = output.read_line(&mut first).map(|_| first);
            let failed = first.is_err();
            if send.send(first).is_ok() && !failed {
                let mut rest = String::new();
                let _ = send.send(output.read_to_string(&mut rest).map(|_| rest));
            }
        });
        receive
    }
    // Waits for a side's next piece of output until `deadline` (none: too far off to reckon).
    let receive_by = |output: &Receiver<std::io::Result<String>>,
                      program: &str,
                      deadline: Option<Instant>,
                      (waiting_for, allowed): (&str, &str)| {
        let received = match deadline {
            Some(deadline) => output.recv_timeout(deadline.saturating_duration_since(Instant::now())),
            None => output.recv().map_err(|_| RecvTimeoutError::Disconnected),
        };
        match received {
            Ok(read) => read.with_context(|| format!("could not read `{program}`'s output")),
            Err(RecvTimeoutError::Timeout) => Err(anyhow::anyhow!(
                "`{program}` did not {waiting_for} within {allowed}; stopped it"
            )),
            Err(RecvTimeoutError::Disconnected) => {
                Err(anyhow::anyhow!("the thread reading `{program}`'s output stopped"))
            }
        }
    };
    let allowed = format!("--side-timeout {}s", timeout.as_secs_f64());
    let mut sides = Sides(Vec::new());
    let mut programs = Vec::new();
    let mut outputs = Vec::new();
    for mut command in commands {
        let program = command.get_program().to_string_lossy().into_owned();
        let mut child = command
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .with_context(|| format!("could not start `{program}`"))?;
        outputs.push(read_aside(child.stdout.take().expect("piped")));
        sides.0.push(child);
        programs.push(program);
    }
    let ready_by = Instant::now().checked_add(timeout);
    for (output, program) in outputs.iter().zip(&programs) {
        let line = receive_by(output, program, ready_by, ("say it was ready", &allowed))?;
        if line.trim() != "ready" {
            anyhow::bail!(
                "`{program}` stopped before it was ready (its messages are above){}",
                match line.trim() {
                    "" => String::new(),
                    printed => format!("; it printed `{printed}`"),
                }
            );
        }
    }
    for (child, program) in sides.0.iter_mut().zip(&programs) {
        writeln!(child.stdin.as_mut().expect("piped"), "go")
            .with_context(|| format!("`{program}` stopped before the round began"))?;
    }
    let reported_by = std::time::Duration::try_from_secs_f64(seconds)
        .ok()
        .and_then(|round| Instant::now().checked_add(round)?.checked_add(timeout));
    let allowed = format!("--seconds {seconds} + {allowed}");
    let mut rows = Vec::new();
    for ((output, program), child) in outputs.iter().zip(&programs).zip(&mut sides.0) {
        let finish = ("finish (print its row and exit)", allowed.as_str());
        let rest = receive_by(output, program, reported_by, finish)?;
        let status = child.wait()?;
        if !status.success() {
            anyhow::bail!("`{program}` failed ({status})");
        }
        rows.push(
            serde_json::from_str::<TrainRow>(rest.trim())
                .with_context(|| format!("unreadable output of `{program}`: `{}`", rest.trim()))?,
        );
    }
    Ok(rows.try_into().expect("two sides"))
}

/// obslearn's side of a side-by-side round: builds the row `WORLD:MEMORY`, takes two updates,
/// prints `ready`, waits for a line on stdin, trains on one thread for `bench.seconds` more and
/// prints the row as JSON. One stage throughout, so the timed updates reuse what the first two
/// set up (environments, rollout buffers, the trunk cache), as PyTorch's side does.
fn synced_row(bench: &TrainBench, row: &str) -> anyhow::Result<()> {
    use crate::learner::{Agent, StageSpec, backend, train_stage};
    const WARM_UP_UPDATES: u64 = 2;
    let (name, memory) = row
        .split_once(':')
        .and_then(|(name, memory)| Some((name, memory.parse::<usize>().ok()?)))
        .ok_or_else(|| anyhow::anyhow!("a row is WORLD:MEMORY, e.g. local:32, not `{row}`"))?;
    let Some((name, world)) = bench_worlds(&[]).into_iter().find(|(known, _)| *known == name) else {
        anyhow::bail!("no bench world `{name}`");
    };
    backend::set_threads(1)?;
    let device = backend::device(crate::learner::Backend::Flex)?;
    let obs_shape = BatchEnv::new(world.clone(), 1, 0).obs_shape();
    let mut agent = Agent::new(
        bench_learner(bench, memory, Numerics::Native),
        obs_shape,
        device,
        0,
    );
    // More steps than any round holds: the deadline ends the stage.
    let stage = StageSpec {
        world,
        steps: u64::MAX / 2,
        masking: Vec::new(),
        seed: 0,
    };
    let mut updates = 0;
    let mut timed_from: Option<(u64, Instant)> = None;
    let mut handshake: std::io::Result<usize> = Ok(0);
    train_stage(&mut agent, &stage, None, &mut |progress| {
        updates += 1;
        match timed_from {
            Some((_, start)) => start.elapsed().as_secs_f64() < bench.seconds,
            None if updates < WARM_UP_UPDATES => true,
            None => {
                println!("ready");
                handshake = std::io::stdin().read_line(&mut String::new());
                timed_from = Some((progress.global_step, Instant::now()));
                handshake.is_ok()
            }
        }
    })?;
    handshake.map_err(|e| anyhow::anyhow!("no go line on stdin: {e}"))?;
    let (before, start) = timed_from.expect("the stage outlasts the warm-up");
    let measured = TrainRow {
        world: name,
        memory,
        steps_per_second: (agent.global_step - before) as f64 / start.elapsed().as_secs_f64(),
    };
    println!("{}", serde_json::to_string(&measured)?);
    Ok(())
}
