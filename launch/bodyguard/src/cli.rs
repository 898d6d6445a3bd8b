//! Subcommands and their arguments.

use anyhow::{anyhow, bail, Context, Result};
use bodyguard_actor::control::{scripted, ControllerKind};
use bodyguard_actor::eval::{evaluate, EvalRow, Evaluee};
use bodyguard_actor::policy::{ActingMode, PolicyController};
use bodyguard_actor::render::render_episode;
use bodyguard_actor::scenario::{parse_scenarios, REGISTRY};
use bodyguard_lab::experiment::BudgetRule;
use bodyguard_run::progress::{Progress, Unit};
use bodyguard_run::table::eval_table;
use bodyguard_run::train::launcher;
use bodyguard_shared::{Algo, Budget, ConfigLayer, SimConfig, TeacherAlgo};
use clap::{Args, Parser, Subcommand};
use serde_json::json;
use std::path::{Path, PathBuf};

#[derive(Parser)]
#[command(name = "bodyguard", version, about = "Robot bodyguards protecting a VIP in a crowd")]
pub struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Evaluate a controller: average residual threat per scenario, with 95% CIs.
    Eval(EvalArgs),
    /// Render one episode as an animated GIF.
    Render(RenderArgs),
    /// Train MAUPG or MADDPG: a learner and N actor processes over iceoryx2 (or --serial),
    /// then evaluate the policy against QLB and random.
    Train(TrainArgs),
    /// Switch a running actor to another scenario (its next episodes come from it).
    Swap(SwapArgs),
    /// Forward a host's iceoryx2 services over Zenoh (learner host <-> actor hosts).
    Bridge(bodyguard_net::bridge::BridgeArgs),
    /// Run this host's share of a multi-host run's actors (and their bridge).
    Actors(bodyguard_run::train::remote::ActorsArgs),
    /// A deployment's private certificate authority and host certificates (mutual TLS
    /// between hosts).
    Certs {
        #[command(subcommand)]
        what: bodyguard_net::certs::CertsCommand,
    },
    /// The paper's experiments (confusion matrix; MAUPG vs MADDPG vs QLB) over seeds, with a
    /// report. Resumable: rerun the same command to continue.
    Experiment {
        #[command(subcommand)]
        what: ExperimentCommand,
    },
    /// A grid of config overrides x seeds under one budget: one ordinary run per point and
    /// seed, each evaluated on the sweep's own held-out episodes beside QLB, ranked by RT / QLB
    /// with 95% CIs over seeds. Resumable: rerun the same command to continue.
    Sweep(SweepCliArgs),
    /// Compare methods (each a set of runs, one per seed) on the same held-out episodes with
    /// rliable's statistics: per-cell CIs over seeds and episodes, baseline-normalised scores,
    /// IQM / mean / median with stratified bootstrap CIs, performance profiles, probability of
    /// improvement; JSON in marl-eval's layout with --out.
    Compare(CompareCliArgs),
    /// Regenerate an experiment's report.md and figures from its saved results.
    Report {
        /// The experiment directory (`--out` of `experiment paper`).
        dir: PathBuf,
    },
    /// Benchmarks.
    Bench {
        #[command(subcommand)]
        what: BenchCommand,
    },
}

#[derive(Args)]
struct SweepCliArgs {
    /// A sweep file (TOML: budget, seeds, episodes, eval_seed, parallel, config, a [grid] of
    /// keys with their values, [[points]] with name and set); the flags below override it.
    #[arg(long, value_name = "FILE")]
    file: Option<PathBuf>,
    /// A grid axis: a dotted config key and its values, `learn.bc_coef=5,10,20` (values are
    /// TOML: quote a string holding a comma). Repeat for more axes; the points are the product.
    #[arg(long = "set", value_name = "KEY=V1,V2")]
    set: Vec<String>,
    /// Training seeds: `1-3`, `1,4,7` (default 1-3).
    #[arg(long)]
    seeds: Option<String>,
    /// Every run's budget: wall time (10m) or env steps (500k) (default 10m).
    #[arg(long)]
    budget: Option<String>,
    /// Base training configuration (TrainConfig TOML) the points' keys are set in.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Evaluation episodes per scenario trained on (default 100).
    #[arg(long)]
    episodes: Option<u64>,
    /// Episode seed of the evaluation: the same episodes for every run and QLB, apart from
    /// every training seed (default 3000000).
    #[arg(long)]
    eval_seed: Option<u64>,
    /// Runs at a time (default 1: a run owns the machine's cores).
    #[arg(long)]
    parallel: Option<usize>,
    /// Output directory (runs/, configs/, logs/, eval/, sweep.json).
    #[arg(long)]
    out: PathBuf,
    /// Print the ranking as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct CompareCliArgs {
    /// Methods: `NAME=RUN_DIR[,RUN_DIR...]` (its runs, one per seed), or a bare run directory.
    #[arg(required = true, value_name = "METHOD")]
    methods: Vec<String>,
    /// The reference at score 1 (no bodyguards is 0): qlb or random.
    #[arg(long, default_value = "qlb")]
    baseline: String,
    /// `all` or a comma-separated list of scenario names: the tasks.
    #[arg(long, default_value = "all")]
    scenario: String,
    /// Episodes per run and scenario.
    #[arg(long, default_value_t = 100)]
    episodes: u64,
    /// Their episode seed (default: the sweep's, apart from every training seed).
    #[arg(long, default_value_t = bodyguard_lab::sweep::SWEEP_EVAL_SEED)]
    eval_seed: u64,
    /// Bootstrap replications (rliable's default: 50000).
    #[arg(long, default_value_t = 50_000)]
    reps: usize,
    /// Write compare.md, compare.json, marl_eval.json and profile.png into DIR.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Print compare.json's content instead of the tables.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct SimArgs {
    /// TOML file of simulator parameters (SimConfig fields; unknown keys are an error).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
}

impl SimArgs {
    fn load(&self) -> Result<SimConfig> {
        match &self.config {
            Some(p) => Ok(SimConfig::load(p)?),
            None => Ok(SimConfig::default()),
        }
    }
}

#[derive(Args)]
struct EvalArgs {
    /// none | random | qlb | policy, or a comma-separated list (rows grouped by scenario).
    /// `policy` needs --checkpoint.
    #[arg(long, default_value = "qlb")]
    controller: String,
    /// Run directory whose latest checkpoint `--controller policy` evaluates.
    #[arg(long, value_name = "RUN_DIR")]
    checkpoint: Option<PathBuf>,
    /// A scenario name, a comma-separated list, or `all`.
    #[arg(long, default_value = "all")]
    scenario: String,
    /// Episodes per scenario.
    #[arg(long, default_value_t = 100)]
    episodes: u64,
    /// Evaluation seed: episode e of every controller is the same scene.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// How `policy` acts: `sample` (the draw it acted with in training: MADDPG's
    /// Gumbel-softmax at the run's temperature, MAPPO's categorical draw; seeded) or `mean`
    /// (the softmax of its logits, no noise).
    #[arg(long, default_value = "sample", value_parser = ActingMode::parse)]
    acting: ActingMode,
    /// Fixed layouts, in place of the simulator's `layouts` (the policy's run's, or
    /// --config's): N > 0 replays the first N layouts of the layout set (episode e plays
    /// layout e mod N; the authors' protocol is 9, and the CIs are then over the layouts),
    /// 0 draws a new layout every episode.
    #[arg(long, value_name = "N")]
    layouts: Option<u32>,
    /// A universal policy (trained with the scenario one-hot) acts on every scenario
    /// evaluated as on this one: its observations carry this scenario's one-hot (a
    /// diagnostic: one scenario's learned behaviour played in another).
    #[arg(long, value_name = "SCENARIO")]
    as_scenario: Option<String>,
    /// Print the rows as a JSON array.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    sim: SimArgs,
}

#[derive(Args)]
struct RenderArgs {
    /// Scenario name.
    #[arg(long)]
    scenario: String,
    /// none | random | qlb | policy (`policy` needs --checkpoint)
    #[arg(long, default_value = "qlb")]
    controller: String,
    /// Run directory whose latest checkpoint `--controller policy` shows.
    #[arg(long, value_name = "RUN_DIR")]
    checkpoint: Option<PathBuf>,
    /// How `policy` acts: `sample` (as in training, and as `eval` runs it by default) or
    /// `mean` (the softmax of its logits).
    #[arg(long, default_value = "sample", value_parser = ActingMode::parse)]
    acting: ActingMode,
    /// Episode seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Output GIF file.
    #[arg(long)]
    out: PathBuf,
    /// Write a frame every N steps (frames are 100 ms apart).
    #[arg(long, default_value_t = 2)]
    every: u32,
    #[command(flatten)]
    sim: SimArgs,
}

#[derive(Args)]
struct TrainArgs {
    /// TOML file with the run's configuration (TrainConfig: top-level fields, [learn], [sim]).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// maupg | maddpg | mappo | ippo (universal MAPPO: shared actor, centralised value; IPPO: local value)
    #[arg(long, value_parser = Algo::parse)]
    algo: Option<Algo>,
    /// `all` or a comma-separated list of scenario names.
    #[arg(long)]
    scenarios: Option<String>,
    /// Environments stepped together per scenario.
    #[arg(long)]
    envs_per_actor: Option<usize>,
    /// Wall time (90s, 10m, 1h) or env steps (500k, 5M).
    #[arg(long, value_parser = Budget::parse)]
    budget: Option<Budget>,
    /// Run seed.
    #[arg(long)]
    seed: Option<u64>,
    /// Episodes per scenario and controller in the final table.
    #[arg(long)]
    eval_episodes: Option<u64>,
    /// Run directory (default: runs/{scenarios}__{algo}__{seed}__{time}).
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// Actor processes (scenarios assigned round-robin).
    #[arg(long)]
    actors: Option<usize>,
    /// The teacher stage (`[teacher] algo`): `auto` (a universal MAPPO teacher first, where
    /// the teacher's share of the budget is long enough), `mappo` (always) or `none` (clone QLB).
    #[arg(long, value_parser = TeacherAlgo::parse)]
    teacher: Option<TeacherAlgo>,
    /// The teacher's own budget (`[teacher] budget`); the student then gets all of --budget.
    /// Unset: `[teacher] share` (0.75) of --budget.
    #[arg(long, value_parser = Budget::parse)]
    teacher_budget: Option<Budget>,
    /// Serial mode: simulation and learning in this one process, no IPC.
    #[arg(long)]
    serial: bool,
    /// Continue the stopped run in RUN_DIR from its latest checkpoint (weights, optimiser
    /// state, targets, counters) with its own config.toml; `--budget` may extend it.
    #[arg(long, value_name = "RUN_DIR", conflicts_with_all = ["config", "algo", "scenarios", "envs_per_actor", "seed", "run_dir", "actors", "serial", "init_from", "teacher", "teacher_budget"])]
    resume: Option<PathBuf>,
    /// Warm start: begin from the trained networks (actors, critics, targets) of the run in
    /// RUN_DIR, same layout, with a fresh optimiser, counters and replay (`[learn] init_from`).
    #[arg(long, value_name = "RUN_DIR")]
    init_from: Option<PathBuf>,
    /// Only the final table on stdout; no progress lines.
    #[arg(long)]
    quiet: bool,
    /// Train only: no final evaluation table.
    #[arg(long)]
    no_eval: bool,
    /// Multi-host: a TOML file naming the run id, this host's Zenoh listen endpoint, its
    /// local actors and the actor hosts (see the book, operations/multi-host.md).
    #[arg(long, value_name = "FILE", conflicts_with = "serial")]
    hosts: Option<PathBuf>,
    /// Multi-host without TLS: a `tcp/` listen endpoint, no certificates (warns).
    #[arg(long, requires = "hosts")]
    insecure: bool,
    /// Print the final table as JSON (as `eval --json`).
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct SwapArgs {
    /// The run directory of a running `bodyguard train`.
    #[arg(long)]
    run: PathBuf,
    /// Actor index.
    #[arg(long)]
    actor: u32,
    /// Scenario name.
    #[arg(long)]
    scenario: String,
}

#[derive(Subcommand)]
enum ExperimentCommand {
    /// The paper's two experiments, per seed: MAUPG, scenario-specific MADDPG (each by the
    /// same recipe on its scenario alone) and the rows that explain the result; every policy
    /// evaluated on every scenario beside QLB, random and none on held-out episodes; write
    /// DIR/report.md.
    Paper(PaperArgs),
    /// Regenerate an experiment's report.md and figures from its saved results (the same as
    /// `bodyguard report DIR`).
    Report {
        /// The experiment directory (`--out` of `experiment paper`).
        dir: PathBuf,
    },
    /// Copy an experiment's results, report and teams (each run's latest actor alone, a few
    /// hundred kB) into a new directory small enough to commit; `experiment report` and
    /// `eval --checkpoint TO/runs/RUN` work on it.
    Export {
        /// The experiment directory.
        dir: PathBuf,
        /// The new directory.
        #[arg(long)]
        to: PathBuf,
    },
    /// The learnability ladder: (a) ring only, (b) fixed layouts, (c) the full task, each a
    /// short serial MADDPG run on one scenario with a pass mark; writes DIR/ladder.json.
    Ladder(LadderCliArgs),
    /// What a trained MADDPG / MAUPG critic makes of QLB's actions: at the states of a few
    /// episodes (driven by QLB, by the policy, or both), per guard, does the value its actor
    /// ascends rank QLB's move above the policy's own (and above a random move), and does the
    /// actor's gradient point towards QLB's move?
    Probe(ProbeCliArgs),
}

#[derive(Args)]
struct ProbeCliArgs {
    /// Run directory (its config.toml and latest checkpoint).
    #[arg(long, value_name = "RUN_DIR")]
    run: PathBuf,
    /// Scenarios (`all` or a comma-separated list; default: the run's).
    #[arg(long)]
    scenarios: Option<String>,
    /// Episodes per scenario and driver.
    #[arg(long, default_value_t = 16)]
    episodes: u64,
    /// Episode seed.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Who acts in the probed episodes: qlb, policy or both.
    #[arg(long, default_value = "both")]
    driver: String,
    /// Probe every this many steps of each episode.
    #[arg(long, default_value_t = 5)]
    every: u64,
    /// Steps of the Monte Carlo check of the critic's ranking of QLB's move (0: no check).
    #[arg(long, default_value_t = 60)]
    mc_horizon: u64,
    /// The Monte Carlo check takes every guard at every this many steps (a multiple of
    /// --every).
    #[arg(long, default_value_t = 50)]
    mc_every: u64,
    /// Print the rows as JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct LadderCliArgs {
    /// The learner's configuration (TrainConfig TOML; default: train's defaults). Each rung
    /// sets algo = maddpg, the scenario, budget and seed, and its own [sim] keys.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Scenario of every rung.
    #[arg(long, default_value = "pie-in-the-face")]
    scenario: String,
    /// Budget of each rung: env steps (300k) or wall time (3m).
    #[arg(long, default_value = "300k", value_parser = Budget::parse)]
    budget: Budget,
    /// Run seed of every rung (evaluation uses seed + 1).
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Evaluation episodes per controller.
    #[arg(long, default_value_t = 100)]
    episodes: u64,
    /// Fixed layouts of rung (b) (the authors' code used 9 in Street, 1 elsewhere).
    #[arg(long, default_value_t = 9)]
    layouts: u32,
    /// Rungs to run, comma-separated.
    #[arg(long, default_value = "a,b,c")]
    rungs: String,
    /// Rungs trained at once (each is one single-threaded process).
    #[arg(long, default_value_t = 2)]
    jobs: usize,
    /// Output directory.
    #[arg(long, default_value = "experiments/ladder")]
    out: PathBuf,
    /// Print the verdicts as JSON instead of a table.
    #[arg(long)]
    json: bool,
}

#[derive(Args)]
struct PaperArgs {
    /// Seeds (each trains MAUPG, the 4 scenario-specific MADDPG runs and the cloning-only
    /// student; the first --extra-seeds also MAUPG without a teacher, MAUPG as SPEC states it
    /// and universal MAPPO).
    #[arg(long, default_value_t = 3)]
    seeds: u64,
    /// Seeds that also train the three extra rows.
    #[arg(long, default_value_t = 1)]
    extra_seeds: u64,
    /// Budget of each training run: wall time (45m) or env steps (20M); under the matched
    /// budget rule, of the universal runs (a specialist's follows its seed's MAUPG run).
    #[arg(long, default_value = "45m")]
    budget_per_run: String,
    /// `matched` (each stage of a scenario's MADDPG run gets as many env steps of its scenario
    /// as the same stage of the same seed's MAUPG run received of it) or `equal` (every run
    /// gets --budget-per-run).
    #[arg(long, default_value = "matched", value_parser = BudgetRule::parse)]
    budget_rule: BudgetRule,
    /// Output directory (results, report.md, figures).
    #[arg(long, default_value = "experiments/paper")]
    out: PathBuf,
    /// Training configuration (TrainConfig TOML); its comment lines go into the report.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Actor processes per training run.
    #[arg(long)]
    actors: Option<usize>,
    /// Held-out evaluation episodes per cell (controller x scenario x seed).
    #[arg(long, default_value_t = 1000)]
    episodes: u64,
}

#[derive(Subcommand)]
enum BenchCommand {
    /// Every part below, in order (about 4 minutes); one JSON object with `--json`.
    All(BenchArgs),
    /// Simulator env-steps/s per scenario, stage split, and bare rapier2d.
    Sim(BenchSimArgs),
    /// An actor with policy inference and publishing, K = 1, 8, 32, 128 envs.
    Actor(BenchArgs),
    /// iceoryx2 across processes: throughput from 1, 2, 4 publishers; batch and weight latency.
    Ipc(BenchArgs),
    /// The stacked MADDPG update against a per-agent loop, batch 1024, 4 agents.
    Learner(BenchArgs),
    /// Learner + 1, 2, 4, 8 actors as `train` runs them, and the serial mode.
    E2e(BenchArgs),
    /// A hostile peer: floods a learner host with bad transition batches (what a flood costs
    /// the authorised actors: `deploy/bench-tls.sh --flood`).
    Flood(bodyguard_net::flood::FloodArgs),
    /// A peer process of `bench ipc` (internal).
    #[command(hide = true)]
    IpcPeer(bodyguard_bench::ipc::PeerArgs),
}

#[derive(Args)]
struct BenchArgs {
    /// Print one JSON object (keys: the parts run) instead of tables.
    #[arg(long)]
    json: bool,
    /// Also write bench.json, bench.txt and (with e2e) scaling.png into DIR.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Tiny sizes, seconds instead of minutes (checks that everything runs; numbers meaningless).
    #[arg(long)]
    quick: bool,
}

#[derive(Args)]
struct BenchSimArgs {
    /// Environments per VecEnv (K).
    #[arg(long, default_value_t = 32)]
    envs: usize,
    /// VecEnv steps timed per scenario (each is K env steps).
    #[arg(long, default_value_t = 500)]
    steps: u64,
    /// A scenario name, a comma-separated list, or `all`.
    #[arg(long, default_value = "all")]
    scenario: String,
    /// Print JSON instead of a table.
    #[arg(long)]
    json: bool,
    /// Also write bench.json and bench.txt into DIR.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    #[command(flatten)]
    sim: SimArgs,
}

pub fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Eval(a) => eval(a),
        Command::Render(a) => render(a),
        Command::Train(a) => train(a),
        Command::Swap(a) => launcher::swap(&a.run, a.actor, &a.scenario),
        Command::Bridge(a) => bodyguard_net::bridge::run(a),
        Command::Actors(a) => bodyguard_run::train::remote::actors(a),
        Command::Certs { what } => bodyguard_net::certs::run(what),
        Command::Experiment { what: ExperimentCommand::Paper(a) } => paper(a),
        Command::Experiment { what: ExperimentCommand::Report { dir } } => {
            bodyguard_lab::report::write(&dir)
        }
        Command::Experiment { what: ExperimentCommand::Export { dir, to } } => {
            let e = bodyguard_lab::experiment::export(&dir, &to)?;
            eprintln!(
                "exported {} teams, {} files, {:.1} MB into {}",
                e.teams,
                e.files,
                e.bytes as f64 / 1e6,
                to.display()
            );
            Ok(())
        }
        Command::Experiment { what: ExperimentCommand::Ladder(a) } => ladder(a),
        Command::Experiment { what: ExperimentCommand::Probe(a) } => probe(a),
        Command::Sweep(a) => sweep(a),
        Command::Compare(a) => compare(a),
        Command::Report { dir } => bodyguard_lab::report::write(&dir),
        Command::Bench { what: BenchCommand::IpcPeer(a) } => bodyguard_bench::ipc::peer(a),
        Command::Bench { what: BenchCommand::Flood(a) } => bodyguard_net::flood::run(a),
        Command::Bench { what } => bench(what),
    }
}

fn sweep(a: SweepCliArgs) -> Result<()> {
    use bodyguard_lab::sweep::{self, SweepFile};
    let (file, file_dir) = match &a.file {
        Some(p) => {
            let text = std::fs::read_to_string(p)
                .with_context(|| format!("cannot read sweep file {}", p.display()))?;
            let f: SweepFile = toml::from_str(&text)
                .with_context(|| format!("invalid sweep file {}", p.display()))?;
            (f, p.parent().map(Path::to_path_buf).unwrap_or_default())
        }
        None => (SweepFile::default(), PathBuf::new()),
    };
    let mut grid: Vec<(String, Vec<toml::Value>)> = Vec::new();
    for (k, v) in file.grid {
        let values = match v {
            toml::Value::Array(a) => a,
            one => vec![one],
        };
        grid.push((k, values));
    }
    for s in &a.set {
        let (k, v) = sweep::parse_set(s)?;
        grid.retain(|(g, _)| *g != k);
        grid.push((k, v));
    }
    let points = sweep::points(&grid, file.points)?;
    let seeds = match (&a.seeds, &file.seeds) {
        (Some(s), _) => sweep::parse_seeds(s)?,
        (None, Some(v)) => sweep::seeds_of(v)?,
        (None, None) => vec![1, 2, 3],
    };
    let config = a.config.clone().or(file.config.map(|c| file_dir.join(c)));
    let base = match &config {
        Some(p) => std::fs::read_to_string(p)
            .with_context(|| format!("cannot read base configuration {}", p.display()))?,
        None => String::new(),
    };
    let plan = sweep::Plan {
        points,
        seeds,
        budget: a.budget.or(file.budget).unwrap_or_else(|| "10m".into()),
        episodes: a.episodes.or(file.episodes).unwrap_or(100),
        eval_seed: a.eval_seed.or(file.eval_seed).unwrap_or(sweep::SWEEP_EVAL_SEED),
        base,
    };
    let exe = std::env::current_exe().context("cannot find the bodyguard binary")?;
    let parallel = a.parallel.or(file.parallel).unwrap_or(1);
    sweep::sweep(sweep::SweepArgs { out: a.out, plan, parallel, exe, json: a.json })
}

fn compare(a: CompareCliArgs) -> Result<()> {
    use bodyguard_lab::compare as c;
    let baseline = match controller_kind(&a.baseline)? {
        k @ (ControllerKind::Qlb | ControllerKind::Random) => k,
        k => bail!("--baseline {k}: the reference must be qlb or random (none is the zero)"),
    };
    let methods = a.methods.iter().map(|m| c::parse_method(m)).collect::<Result<Vec<_>>>()?;
    let args = c::CompareArgs {
        methods,
        scenarios: parse_scenarios(&a.scenario)?,
        baseline,
        episodes: a.episodes,
        eval_seed: a.eval_seed,
        reps: a.reps,
        out: a.out,
    };
    let result = c::compare(&args)?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&result)?);
    } else {
        print!("{}", c::tables(&result));
    }
    Ok(())
}

fn controller_kind(s: &str) -> Result<ControllerKind> {
    s.parse::<ControllerKind>().map_err(|e| anyhow::anyhow!("{e}, policy"))
}

fn train(a: TrainArgs) -> Result<()> {
    if let Some(dir) = &a.resume {
        let path = dir.join("config.toml");
        if !path.exists() {
            bail!("{} is not a run directory (no config.toml)", dir.display());
        }
        let layer = ConfigLayer::load(&path)?;
        let mut cfg = layer.resolve()?;
        if let Some(v) = a.budget {
            cfg.budget = v;
        }
        if let Some(v) = a.eval_episodes {
            cfg.eval_episodes = v;
        }
        let run =
            bodyguard_run::train::Run { cfg, layer, dir: dir.clone(), resume: true, hosts: None };
        if a.no_eval {
            bodyguard_run::train::fit(&run, false, a.quiet)?;
            return Ok(());
        }
        let rows = bodyguard_run::train::train(&run, false, a.quiet)?;
        return print_run(&run.dir, &rows, a.json);
    }
    // The file, and the flag that chooses the algorithm (and so its defaults), as one layer.
    let mut layer = match &a.config {
        Some(p) => ConfigLayer::load(p)?,
        None => ConfigLayer::default(),
    };
    if let Some(v) = a.algo {
        layer = layer.with_algo(v);
    }
    if let Some(v) = a.teacher {
        layer = layer.with(&["teacher", "algo"], v);
    }
    if let Some(v) = a.teacher_budget {
        layer = layer.with(&["teacher", "budget"], v);
    }
    let mut cfg = layer.resolve()?;
    if let Some(v) = a.scenarios {
        cfg.scenarios = v.parse()?;
    }
    if let Some(v) = a.actors {
        cfg.actors = v;
    }
    if let Some(v) = a.envs_per_actor {
        cfg.envs_per_actor = v;
    }
    if let Some(v) = a.budget {
        cfg.budget = v;
    }
    if let Some(v) = a.seed {
        cfg.seed = v;
    }
    if let Some(v) = a.eval_episodes {
        cfg.eval_episodes = v;
    }
    if let Some(v) = a.init_from {
        cfg.learn.init_from = Some(v);
    }
    let dir =
        a.run_dir.unwrap_or_else(|| bodyguard_run::train::default_run_dir(Path::new("runs"), &cfg));
    let hosts = match &a.hosts {
        Some(p) => {
            let h = bodyguard_run::train::Hosts::load(p, a.insecure)?;
            cfg.actors = h.total_actors();
            Some(h)
        }
        None => None,
    };
    let run = bodyguard_run::train::Run { cfg, layer, dir, resume: false, hosts };
    if a.no_eval {
        bodyguard_run::train::fit(&run, a.serial, a.quiet)?;
        return Ok(());
    }
    let rows = bodyguard_run::train::train(&run, a.serial, a.quiet)?;
    print_run(&run.dir, &rows, a.json)
}

/// A trained run's final table, and (not with --json) its time to QLB where it measured one.
fn print_run(dir: &Path, rows: &[EvalRow], json: bool) -> Result<()> {
    print_rows(rows, json)?;
    if let (false, Some(line)) = (json, bodyguard_run::train::ttq::line(dir)) {
        println!("{line}");
    }
    Ok(())
}

fn print_rows(rows: &[EvalRow], json: bool) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(&rows_json(rows))?);
    } else {
        print!("{}", eval_table(rows));
    }
    Ok(())
}

fn paper(a: PaperArgs) -> Result<()> {
    let layer = match &a.config {
        Some(p) => ConfigLayer::load(p)?,
        None => ConfigLayer::default(),
    };
    let mut cfg = layer.resolve()?;
    if let Some(n) = a.actors {
        cfg.actors = n;
    }
    let command = std::iter::once("bodyguard".to_string())
        .chain(std::env::args().skip(1))
        .collect::<Vec<_>>()
        .join(" ");
    let out = a.out.clone();
    bodyguard_lab::experiment::paper(bodyguard_lab::experiment::PaperArgs {
        seeds: a.seeds,
        budget_per_run: a.budget_per_run,
        budget_rule: a.budget_rule,
        out: a.out,
        cfg,
        layer,
        config_file: a.config,
        episodes: a.episodes,
        extra_seeds: a.extra_seeds,
        command,
    })?;
    bodyguard_lab::report::write(&out)
}

fn probe(a: ProbeCliArgs) -> Result<()> {
    let rows = bodyguard_lab::probe::probe(&bodyguard_lab::probe::ProbeArgs {
        drivers: bodyguard_lab::probe::Driver::parse_list(&a.driver)?,
        run: a.run,
        scenarios: a.scenarios,
        episodes: a.episodes,
        seed: a.seed,
        every: a.every,
        mc_horizon: a.mc_horizon,
        mc_every: a.mc_every,
    })?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        print!("{}", bodyguard_lab::probe::table(&rows));
    }
    Ok(())
}

fn ladder(a: LadderCliArgs) -> Result<()> {
    let cfg = match &a.config {
        Some(p) => bodyguard_shared::TrainConfig::load(p)?,
        None => bodyguard_shared::TrainConfig::default(),
    };
    let report = bodyguard_lab::ladder::ladder(&bodyguard_lab::ladder::LadderArgs {
        cfg,
        scenario: a.scenario,
        budget: a.budget,
        seed: a.seed,
        episodes: a.episodes,
        layouts: a.layouts,
        rungs: a.rungs,
        jobs: a.jobs,
        out: a.out,
    })?;
    if a.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", bodyguard_lab::ladder::table(&report));
    }
    Ok(())
}

fn eval(a: EvalArgs) -> Result<()> {
    let names: Vec<&str> = a.controller.split(',').map(str::trim).collect();
    let kinds = names
        .iter()
        .filter(|&&n| n != "policy")
        .map(|s| controller_kind(s))
        .collect::<Result<Vec<_>>>()?;
    let mut policy = if names.contains(&"policy") {
        let dir =
            a.checkpoint.as_ref().context("--controller policy needs --checkpoint RUN_DIR")?;
        let p = PolicyController::load(dir)?.with_acting(a.acting);
        Some(match &a.as_scenario {
            Some(name) => {
                let id = bodyguard_shared::scenario::scenario_id(name)?;
                p.with_scenario_onehot(id).map_err(|e| anyhow!("--as-scenario {name}: {e}"))?
            }
            None => p,
        })
    } else {
        if a.as_scenario.is_some() {
            bail!("--as-scenario is for --controller policy");
        }
        None
    };
    // A policy is evaluated in the simulator it was trained in, unless --config says otherwise.
    let mut sim = match (&policy, &a.sim.config) {
        (Some(p), None) => p.meta.sim.clone(),
        _ => a.sim.load()?,
    };
    if let Some(n) = a.layouts {
        sim.layouts = n;
    }
    let scenarios = parse_scenarios(&a.scenario)?;
    if a.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    let mut rows: Vec<EvalRow> = Vec::new();
    let per = (kinds.len() + usize::from(policy.is_some())) as u64;
    let progress = Progress::bar_only(scenarios.len() as u64 * per, Unit::Items);
    for &id in &scenarios {
        progress.update(rows.len() as u64, &format!("eval: {}", REGISTRY[id].name));
        if let Some(p) = policy.as_mut() {
            let label = p.label();
            rows.push(evaluate(id, Evaluee::Policy(p), &label, a.episodes, a.seed, &sim));
        }
        for &kind in &kinds {
            let label = kind.to_string();
            rows.push(evaluate(id, Evaluee::Scripted(kind), &label, a.episodes, a.seed, &sim));
        }
    }
    progress.finish();
    if a.json {
        println!("{}", serde_json::to_string_pretty(&rows_json(&rows))?);
    } else {
        print!("{}", eval_table(&rows));
    }
    Ok(())
}

fn rows_json(rows: &[EvalRow]) -> serde_json::Value {
    rows.iter()
        .map(|r| {
            json!({
                "scenario": r.scenario,
                "controller": r.controller,
                "episodes": r.episodes,
                "ci_units": r.ci_units,
                "avg_rt": r.avg_rt,
                "avg_rt_ci95": r.avg_rt_ci95,
                "avg_tt": r.avg_tt,
                "goal_reached": r.goal_reached,
                "mean_len": r.mean_len,
                "ring_frac": r.ring_frac,
                "cover_frac": r.cover_frac,
                "mean_guard_dist": r.mean_guard_dist,
                "mean_return": r.mean_return,
                "mean_return_ci95": r.mean_return_ci95,
            })
        })
        .collect()
}

fn render(a: RenderArgs) -> Result<()> {
    let id = bodyguard_actor::scenario_id(&a.scenario)?;
    let file = std::fs::File::create(&a.out)
        .with_context(|| format!("cannot create {}", a.out.display()))?;
    let out = std::io::BufWriter::new(file);
    let s = if a.controller == "policy" {
        let dir =
            a.checkpoint.as_ref().context("--controller policy needs --checkpoint RUN_DIR")?;
        let mut p = PolicyController::load(dir)?.with_acting(a.acting);
        // The policy is shown in the simulator it was trained in, unless --config says
        // otherwise (as `eval` does).
        let sim = if a.sim.config.is_some() { a.sim.load()? } else { p.meta.sim.clone() };
        let label = format!("{} {}", REGISTRY[id].name, p.meta.algo);
        // Its draws seeded as `eval` seeds them on this scenario and seed.
        p.reseed(bodyguard_actor::eval::controller_seed(a.seed, id));
        let onehot = p.onehot();
        render_episode(id, &mut p, true, onehot, &label, a.seed, &sim, a.every, out)
    } else {
        if a.checkpoint.is_some() {
            bail!("--checkpoint is for --controller policy");
        }
        let sim = a.sim.load()?;
        let kind = controller_kind(&a.controller)?;
        let mut c = scripted(kind, &sim, a.seed ^ 0x5EED);
        let label = format!("{} {}", REGISTRY[id].name, kind);
        render_episode(id, c.as_mut(), kind.has_guards(), false, &label, a.seed, &sim, a.every, out)
    }
    .with_context(|| format!("writing {}", a.out.display()))?;
    println!(
        "wrote {}: {} frames, {} steps, average residual threat {:.4}",
        a.out.display(),
        s.frames,
        s.steps,
        s.avg_rt
    );
    Ok(())
}

fn bench(what: BenchCommand) -> Result<()> {
    // The learner processes get OpenBLAS's right kernel from the launcher; so does this one.
    if let Some(core) = bodyguard_run::train::supervisor::openblas_coretype() {
        let mut cmd = std::process::Command::new(std::env::current_exe()?);
        // Killing this waiting parent stops the benchmark too.
        let status = bodyguard_run::train::supervisor::tie_to_parent(&mut cmd)
            .args(std::env::args_os().skip(1))
            .env("OPENBLAS_CORETYPE", core)
            .env("OPENBLAS_NUM_THREADS", "1")
            .status()?;
        std::process::exit(status.code().unwrap_or(2));
    }
    let (parts, args): (Vec<bodyguard_bench::Part>, BenchArgs) = match what {
        BenchCommand::Sim(a) => {
            let sim = a.sim.load()?;
            let scenarios = parse_scenarios(&a.scenario)?;
            let p = bodyguard_bench::sim::run_with(a.envs, a.steps, &scenarios, &sim)?;
            (vec![p], BenchArgs { json: a.json, out: a.out, quick: false })
        }
        BenchCommand::All(a) => {
            let o = bodyguard_bench::Opts { quick: a.quick };
            let mut v = Vec::new();
            for name in bodyguard_bench::PARTS {
                if !a.json {
                    eprintln!("bench {name} ...");
                }
                let p = bodyguard_bench::part(name, o)?;
                if !a.json {
                    println!("{}", p.table);
                }
                v.push(p);
            }
            (v, a)
        }
        BenchCommand::Actor(a) => {
            (vec![bodyguard_bench::part("actor", bodyguard_bench::Opts { quick: a.quick })?], a)
        }
        BenchCommand::Ipc(a) => {
            (vec![bodyguard_bench::part("ipc", bodyguard_bench::Opts { quick: a.quick })?], a)
        }
        BenchCommand::Learner(a) => {
            (vec![bodyguard_bench::part("learner", bodyguard_bench::Opts { quick: a.quick })?], a)
        }
        BenchCommand::E2e(a) => {
            (vec![bodyguard_bench::part("e2e", bodyguard_bench::Opts { quick: a.quick })?], a)
        }
        BenchCommand::IpcPeer(_) | BenchCommand::Flood(_) => unreachable!("handled in run"),
    };
    let mut obj = serde_json::Map::new();
    obj.insert("machine".into(), bodyguard_bench::machine());
    let mut text = String::new();
    for p in &parts {
        obj.insert(p.key.into(), p.json.clone());
        text.push_str(&p.table);
        text.push('\n');
    }
    let v = serde_json::Value::Object(obj);
    if args.json {
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else if parts.len() == 1 {
        print!("{text}");
    }
    if let Some(dir) = &args.out {
        bodyguard_bench::save(dir, &v, &text)?;
        eprintln!("wrote {}", dir.display());
    }
    Ok(())
}
