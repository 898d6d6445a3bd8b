//! One supervisor for the processes a host runs: the learner host's learner, bridge and actors
//! (`bodyguard train`), an actor host's bridge and actors (`bodyguard actors`).
//!
//! It spawns each worker with its log file in the run directory, ties the worker to the
//! supervisor's life (`PR_SET_PDEATHSIG`: a supervisor that dies, even by SIGKILL, takes its
//! workers down with SIGTERM instead of leaving orphans that hold iceoryx2 services and CPU),
//! notices exits, decides by each worker's [`Restart`] policy, respawns with arguments the
//! caller builds for the new generation, and stops them at the end. What an exit *means* (a
//! learner that reported an error, a bridge whose counters must be kept) stays with the caller:
//! [`Supervisor::poll`] reports every exit with the policy's verdict.
//!
//! Restarts back off: a worker that dies within [`STABLE`] of its start waits before its next
//! start, twice as long each time from [`BACKOFF_FIRST`] up to [`BACKOFF_MAX`] (an expired
//! certificate or a port taken would otherwise restart it many times a second); one that
//! lived longer is restarted at once.

use anyhow::{Context, Result};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

/// The first wait before restarting a worker that died soon after its start.
pub const BACKOFF_FIRST: Duration = Duration::from_millis(100);
/// The longest wait before a restart.
pub const BACKOFF_MAX: Duration = Duration::from_secs(10);
/// An incarnation that lived this long restarts at once, and its back-off starts over.
pub const STABLE: Duration = Duration::from_secs(30);

/// The wait before the next start of a worker whose last wait was `prev` and whose last
/// incarnation lived `lived`.
pub fn next_backoff(prev: Duration, lived: Duration) -> Duration {
    if lived >= STABLE {
        Duration::ZERO
    } else {
        (prev * 2).clamp(BACKOFF_FIRST, BACKOFF_MAX)
    }
}

/// When a worker that exited is started again.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Restart {
    /// Whatever the exit (actors of a running run, bridges).
    Always,
    /// Unless it exited 0 (an actor host's actors exit 0 when the learner host says STOP).
    OnFailure,
    /// Only when a signal killed it (a crash), at most `max` times; an exit it chose (an
    /// error it reported) is final (the learner).
    OnSignal {
        /// Restarts allowed over the worker's life.
        max: u32,
    },
}

impl Restart {
    /// Whether a worker that exited with `status` after `restarts` restarts is started again.
    pub fn wants(self, status: &ExitStatus, restarts: u32) -> bool {
        match self {
            Restart::Always => true,
            Restart::OnFailure => !status.success(),
            Restart::OnSignal { max } => status.signal().is_some() && restarts < max,
        }
    }
}

/// `OPENBLAS_CORETYPE` for workers: Debian 12's OpenBLAS 0.3.21 does not recognise some newer
/// CPUs and falls back to its slowest kernel; on AVX-512 machines `SkylakeX` is correct and
/// about 3x faster. An explicit setting in the environment is always kept.
pub fn openblas_coretype() -> Option<&'static str> {
    if std::env::var_os("OPENBLAS_CORETYPE").is_some() {
        return None;
    }
    let cpu = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    cpu.lines()
        .find(|l| l.starts_with("flags"))
        .filter(|l| l.split_whitespace().any(|f| f == "avx512f"))
        .map(|_| "SkylakeX")
}

/// Make `cmd`'s process receive SIGTERM when the thread that spawns it exits (the supervisor's
/// main thread: the supervisor). A child that finds its parent already gone fails to start.
pub fn tie_to_parent(cmd: &mut Command) -> &mut Command {
    let parent = std::process::id() as libc::pid_t;
    // SAFETY: the closure runs in the child between fork and exec and calls only prctl(2) and
    // getppid(2), both async-signal-safe; it touches no memory of the parent's heap.
    unsafe {
        cmd.pre_exec(move || {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM as libc::c_ulong, 0, 0, 0) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            if libc::getppid() != parent {
                return Err(std::io::Error::other(
                    "the supervisor exited before its worker started",
                ));
            }
            Ok(())
        })
    }
}

/// A readable reason for an exit: "exit status: 1", "killed by signal 9".
pub fn describe(st: &ExitStatus) -> String {
    match st.signal() {
        Some(sig) => format!("killed by signal {sig}"),
        None => st.to_string(),
    }
}

/// Send `sig` to `child` (one we spawned and have not reaped).
pub fn signal(child: &Child, sig: i32) {
    // SAFETY: kill(2) has no memory-safety preconditions; the pid is our unreaped child's.
    unsafe {
        libc::kill(child.id() as i32, sig);
    }
}

/// Wait up to `t` for `child` to exit; SIGKILL it after that. Whether it exited in time.
pub fn reap(child: &mut Child, t: Duration) -> bool {
    let start = Instant::now();
    while start.elapsed() < t {
        if let Ok(Some(_)) = child.try_wait() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let _ = child.kill();
    let _ = child.wait();
    false
}

/// One supervised process.
pub struct Worker<K> {
    /// The caller's description of it (role, id, what it runs).
    pub kind: K,
    /// Its log's name: `logs/<log>.log` in the run directory.
    pub log: String,
    exe: PathBuf,
    child: Child,
    /// Incarnations before this one: how often it was restarted.
    pub generation: u32,
    policy: Restart,
    /// Still being supervised: false once it exited and was not restarted.
    pub running: bool,
    /// When the current incarnation started.
    started: Instant,
    /// The wait before its last start ([`next_backoff`]).
    pub backoff: Duration,
    /// A restart waiting out its back-off: when, and with which arguments.
    pending: Option<(Instant, Vec<String>)>,
}

impl<K> Worker<K> {
    /// The current incarnation's pid (the last one's while a restart waits).
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    /// Whether its restart is waiting out a back-off.
    pub fn waiting(&self) -> bool {
        self.pending.is_some()
    }
}

/// A worker's exit as [`Supervisor::poll`] saw it.
#[derive(Debug, Clone, Copy)]
pub struct Exited {
    /// Which worker ([`Supervisor::worker`]).
    pub index: usize,
    /// How it ended.
    pub status: ExitStatus,
    /// The policy's verdict: the caller should [`Supervisor::respawn`] it. When false the
    /// worker is no longer running.
    pub restart: bool,
}

/// The processes of one host, each with a restart policy.
pub struct Supervisor<K> {
    logs: PathBuf,
    workers: Vec<Worker<K>>,
    /// Restarts started by [`Supervisor::poll`] (their back-off over) since
    /// [`Supervisor::take_started`] last looked: their pids are new.
    started: bool,
}

impl<K> Supervisor<K> {
    /// Workers log into `logs` (created if missing), one file each, appended across restarts.
    pub fn new(logs: impl Into<PathBuf>) -> Result<Self> {
        let logs = logs.into();
        std::fs::create_dir_all(&logs).with_context(|| format!("creating {}", logs.display()))?;
        Ok(Self { logs, workers: Vec::new(), started: false })
    }

    fn spawn(&self, exe: &Path, log: &str, args: &[String]) -> Result<Child> {
        let path = self.logs.join(format!("{log}.log"));
        let f = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(&path)
            .with_context(|| format!("opening {}", path.display()))?;
        let mut cmd = Command::new(exe);
        if let Some(core) = openblas_coretype() {
            cmd.env("OPENBLAS_CORETYPE", core);
        }
        cmd.args(args)
            .env("OPENBLAS_NUM_THREADS", "1")
            .stdin(Stdio::null())
            .stdout(Stdio::from(f.try_clone()?))
            .stderr(Stdio::from(f));
        tie_to_parent(&mut cmd).spawn().with_context(|| format!("spawning {}", exe.display()))
    }

    /// Start a worker; returns its index.
    pub fn start(
        &mut self,
        kind: K,
        log: &str,
        exe: &Path,
        args: &[String],
        policy: Restart,
    ) -> Result<usize> {
        let child = self.spawn(exe, log, args)?;
        self.workers.push(Worker {
            kind,
            log: log.into(),
            exe: exe.into(),
            child,
            generation: 0,
            policy,
            running: true,
            started: Instant::now(),
            backoff: Duration::ZERO,
            pending: None,
        });
        Ok(self.workers.len() - 1)
    }

    /// Every running worker that exited since the last call, with its policy's verdict.
    /// Workers the policy does not restart are marked not running.
    /// Restarts whose back-off is over are started here.
    pub fn poll(&mut self) -> Vec<Exited> {
        let now = Instant::now();
        for index in 0..self.workers.len() {
            let w = &self.workers[index];
            let due = matches!(&w.pending, Some((at, _)) if *at <= now) && w.running;
            if !due {
                continue;
            }
            let (_, args) = self.workers[index].pending.take().expect("pending");
            let (exe, log) = (self.workers[index].exe.clone(), self.workers[index].log.clone());
            match self.spawn(&exe, &log, &args) {
                Ok(child) => {
                    let w = &mut self.workers[index];
                    w.child = child;
                    w.started = Instant::now();
                    self.started = true;
                }
                Err(e) => {
                    tracing::error!("restarting {log}: {e:#}; it is not supervised any more");
                    self.workers[index].running = false;
                }
            }
        }
        let mut out = Vec::new();
        for (index, w) in self.workers.iter_mut().enumerate() {
            if !w.running || w.pending.is_some() {
                continue;
            }
            if let Ok(Some(status)) = w.child.try_wait() {
                let restart = w.policy.wants(&status, w.generation);
                w.running = restart;
                out.push(Exited { index, status, restart });
            }
        }
        out
    }

    /// Whether [`Supervisor::poll`] started a delayed restart since the last call: a worker's
    /// pid changed without an exit to show for it (a caller that lists pids writes them again).
    pub fn take_started(&mut self) -> bool {
        std::mem::take(&mut self.started)
    }

    /// Start worker `index` again as its next generation, with the arguments `args` builds
    /// (it sees the worker with its generation already advanced): at once when its last
    /// incarnation lived [`STABLE`] or longer, else after its back-off ([`next_backoff`]),
    /// started by a later [`Supervisor::poll`].
    pub fn respawn(
        &mut self,
        index: usize,
        args: impl FnOnce(&Worker<K>) -> Vec<String>,
    ) -> Result<()> {
        let w = &mut self.workers[index];
        w.generation += 1;
        w.backoff = next_backoff(w.backoff, w.started.elapsed());
        let args = args(w);
        w.running = true;
        if w.backoff > Duration::ZERO {
            w.pending = Some((Instant::now() + w.backoff, args));
            return Ok(());
        }
        let (exe, log) = (w.exe.clone(), w.log.clone());
        let child = self.spawn(&exe, &log, &args)?;
        let w = &mut self.workers[index];
        w.child = child;
        w.started = Instant::now();
        Ok(())
    }

    /// Worker `index`.
    pub fn worker(&self, index: usize) -> &Worker<K> {
        &self.workers[index]
    }

    /// Every worker, in start order.
    pub fn workers(&self) -> &[Worker<K>] {
        &self.workers
    }

    /// Every worker, mutably (the caller's `kind` may change: an actor's scenarios).
    pub fn workers_mut(&mut self) -> &mut [Worker<K>] {
        &mut self.workers
    }

    /// Send `sig` to every running worker that `which` picks.
    pub fn signal(&self, which: impl Fn(&K) -> bool, sig: i32) {
        // A worker waiting out its back-off has no process (its last pid may be reused).
        for w in self.workers.iter().filter(|w| w.running && w.pending.is_none() && which(&w.kind))
        {
            signal(&w.child, sig);
        }
    }

    /// Wait for every running worker that `which` picks to exit, all within one deadline
    /// `within` (they stop in parallel; each gets at least 50 ms), SIGKILLing those still
    /// there after it. They are no longer running afterwards. Returns how many had to be
    /// killed.
    pub fn reap(&mut self, which: impl Fn(&K) -> bool, within: Duration) -> usize {
        let start = Instant::now();
        let mut killed = 0;
        for w in self.workers.iter_mut().filter(|w| w.running && which(&w.kind)) {
            if w.pending.take().is_some() {
                w.running = false;
                continue;
            }
            let left = within.saturating_sub(start.elapsed()).max(Duration::from_millis(50));
            if !reap(&mut w.child, left) {
                killed += 1;
            }
            w.running = false;
        }
        killed
    }
}

impl<K> Drop for Supervisor<K> {
    /// A supervisor that returns early (an error) stops what it started.
    fn drop(&mut self) {
        self.signal(|_| true, libc::SIGTERM);
        self.reap(|_| true, Duration::from_secs(3));
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn exit(code: i32) -> ExitStatus {
        ExitStatus::from_raw(code << 8)
    }

    fn killed(sig: i32) -> ExitStatus {
        ExitStatus::from_raw(sig)
    }

    #[test]
    fn policies_decide_restarts() {
        assert!(Restart::Always.wants(&exit(0), 100));
        assert!(Restart::OnFailure.wants(&exit(1), 0));
        assert!(Restart::OnFailure.wants(&killed(libc::SIGKILL), 0));
        assert!(!Restart::OnFailure.wants(&exit(0), 0), "a clean exit is a stop");
        let learner = Restart::OnSignal { max: 5 };
        assert!(learner.wants(&killed(libc::SIGKILL), 0), "a crash is restarted");
        assert!(!learner.wants(&exit(1), 0), "an error it reported ends the run");
        assert!(learner.wants(&killed(libc::SIGSEGV), 4));
        assert!(!learner.wants(&killed(libc::SIGSEGV), 5), "at most five restarts");
    }

    #[test]
    fn quick_deaths_back_off_doubling_up_to_a_cap_and_a_long_life_starts_over() {
        let quick = Duration::from_millis(5);
        let mut b = Duration::ZERO;
        let mut waits = Vec::new();
        for _ in 0..12 {
            b = next_backoff(b, quick);
            waits.push(b.as_millis());
        }
        assert_eq!(&waits[..5], [100, 200, 400, 800, 1600]);
        assert_eq!(*waits.last().unwrap(), BACKOFF_MAX.as_millis(), "capped");
        assert_eq!(next_backoff(BACKOFF_MAX, STABLE), Duration::ZERO, "a stable run resets it");
    }

    #[test]
    fn a_restart_started_after_its_back_off_says_its_pid_changed() {
        let dir = tempfile::tempdir().unwrap();
        let dir = dir.path();
        let mut s = Supervisor::new(dir.join("logs")).unwrap();
        let sh = Path::new("/bin/sh");
        let i = s.start("w", "w", sh, &["-c".into(), "exit 3".into()], Restart::Always).unwrap();
        let old = s.worker(i).pid();
        let _ = wait_exits(&mut s);
        assert!(!s.take_started(), "an exit is not a start");
        s.respawn(i, |_| vec!["-c".into(), "sleep 5".into()]).unwrap();
        assert!(s.worker(i).waiting() && !s.take_started(), "waiting out its back-off");
        let t = Instant::now();
        while s.worker(i).waiting() {
            assert!(s.poll().is_empty());
            assert!(t.elapsed() < Duration::from_secs(2), "never started");
            std::thread::sleep(Duration::from_millis(5));
        }
        assert!(s.take_started(), "poll started it: its pid is new");
        assert!(!s.take_started(), "said once");
        assert_ne!(s.worker(i).pid(), old);
        s.signal(|_| true, libc::SIGKILL);
        s.reap(|_| true, Duration::from_secs(1));
    }

    #[test]
    fn a_restart_waits_out_its_back_off_and_a_waiting_worker_is_never_signalled() {
        let dir = tempfile::tempdir().unwrap();
        let dir = dir.path();
        let mut s = Supervisor::new(dir.join("logs")).unwrap();
        let sh = Path::new("/bin/sh");
        let i = s.start("w", "w", sh, &["-c".into(), "exit 3".into()], Restart::Always).unwrap();
        for round in 0..3u32 {
            let e = wait_exits(&mut s);
            assert_eq!((e.len(), e[0].restart), (1, true), "round {round}");
            let t = Instant::now();
            s.respawn(i, |_| vec!["-c".into(), "exit 3".into()]).unwrap();
            let want = BACKOFF_FIRST * 2u32.pow(round);
            assert_eq!(s.worker(i).backoff, want);
            assert!(s.worker(i).waiting() && s.worker(i).running);
            // Not started before its time: nothing exits while it waits.
            while t.elapsed() < want.saturating_sub(Duration::from_millis(30)) {
                assert!(s.poll().is_empty() && s.worker(i).waiting());
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        // Stopping a waiting worker signals no process and drops its restart.
        let _ = wait_exits(&mut s);
        s.respawn(i, |_| vec!["-c".into(), "exit 3".into()]).unwrap();
        assert!(s.worker(i).waiting());
        s.signal(|_| true, libc::SIGKILL);
        assert_eq!(s.reap(|_| true, Duration::from_secs(1)), 0);
        assert!(!s.worker(i).running && !s.worker(i).waiting());
        std::thread::sleep(BACKOFF_MAX.min(Duration::from_secs(2)));
        assert!(s.poll().is_empty(), "a dropped restart never starts");
        let log = std::fs::read_to_string(dir.join("logs/w.log")).unwrap_or_default();
        assert!(log.is_empty(), "{log}");
    }

    fn wait_exits(s: &mut Supervisor<&'static str>) -> Vec<Exited> {
        let t = Instant::now();
        loop {
            let e = s.poll();
            if !e.is_empty() || t.elapsed() > Duration::from_secs(10) {
                return e;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
    }

    #[test]
    fn exits_are_reported_restarted_by_policy_and_logged() {
        let dir = tempfile::tempdir().unwrap();
        let dir = dir.path();
        let mut s = Supervisor::new(dir.join("logs")).unwrap();
        let sh = Path::new("/bin/sh");
        let script = |g: u32| vec!["-c".into(), format!("echo generation {g}; kill -9 $$")];
        let crash =
            s.start("crash", "crash", sh, &script(0), Restart::OnSignal { max: 1 }).unwrap();
        let e = wait_exits(&mut s);
        assert_eq!((e.len(), e[0].index, e[0].restart), (1, crash, true));
        assert_eq!(e[0].status.signal(), Some(libc::SIGKILL));
        s.respawn(crash, |w| script(w.generation)).unwrap();
        assert_eq!(s.worker(crash).generation, 1);
        let e = wait_exits(&mut s);
        assert!(!e[0].restart, "the second crash is past max = 1");
        assert!(!s.worker(crash).running);
        let log = std::fs::read_to_string(dir.join("logs/crash.log")).unwrap();
        assert_eq!(log, "generation 0\ngeneration 1\n", "one log, appended across restarts");

        let done = s.start("done", "done", sh, &["-c".into(), "exit 0".into()], Restart::OnFailure);
        let e = wait_exits(&mut s);
        assert_eq!((e[0].index, e[0].restart), (done.unwrap(), false), "exit 0 is final");

        let sleeper =
            s.start("sleep", "sleep", sh, &["-c".into(), "sleep 30".into()], Restart::Always);
        let sleeper = sleeper.unwrap();
        let pid = s.worker(sleeper).pid();
        s.signal(|k| *k == "sleep", libc::SIGTERM);
        assert_eq!(s.reap(|k| *k == "sleep", Duration::from_secs(5)), 0, "SIGTERM stopped it");
        // SAFETY: kill(2) with signal 0 only checks that the pid exists.
        assert_ne!(unsafe { libc::kill(pid as i32, 0) }, 0, "reaped");
        assert!(s.poll().is_empty(), "a reaped worker is not reported as an exit");
    }
}
