//! The one way `slimdog` builds the command line of another workspace binary it starts
//! (`slimdog-sim`, `rt-controller`, `optimizer`, `viewer-bridge`, or `slimdog` itself):
//! [`ChildCommand`] finds the binary beside this one ([`sibling`]) and sets the choices the
//! callers share — stderr and stdout to log files, dying with this process, a process group of
//! its own, a CPU — and gives a [`std::process::Command`] for the arguments and the start.
//! External tools (avrdude, stress-ng, `--version` probes) are started with a plain `Command`.
//! [`sim_engines`] asks slimdog-sim which physics engines it was built with.

use std::fs::File;
use std::path::{Path, PathBuf};
use std::process::Command;

use anyhow::{Context, bail};

/// The workspace binary `name` beside this process's executable; an error saying to build the
/// workspace when it is not there.
pub(crate) fn sibling(name: &str) -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("slimdog: cannot find its own executable")?;
    let dir = exe
        .parent()
        .context("slimdog: its executable has no directory")?;
    let path = dir.join(name);
    if !path.exists() {
        bail!(
            "slimdog: {} is not built beside {} (build the workspace: cargo build --release)",
            name,
            exe.display()
        );
    }
    Ok(path)
}

/// A log file for a child's stderr or stdout, created (truncated) at `path`.
fn log_file(path: &Path) -> anyhow::Result<File> {
    File::create(path).with_context(|| format!("creating {}", path.display()))
}

/// The command of a workspace binary being started, with the choices made before it is given
/// as a [`Command`] ([`ChildCommand::command`]).
pub(crate) struct ChildCommand {
    cmd: Command,
    dies_with_parent: bool,
    own_group: bool,
    cpu: Option<usize>,
}

impl ChildCommand {
    fn new(program: PathBuf) -> Self {
        Self {
            cmd: Command::new(program),
            dies_with_parent: false,
            own_group: false,
            cpu: None,
        }
    }

    /// The workspace binary `binary`, found beside this one ([`sibling`]).
    pub(crate) fn of(binary: &str) -> anyhow::Result<Self> {
        Ok(Self::new(sibling(binary)?))
    }

    /// This `slimdog` executable itself (for `slimdog run`, `slimdog replay` as a child).
    pub(crate) fn slimdog() -> anyhow::Result<Self> {
        let exe = std::env::current_exe().context("slimdog: cannot find its own executable")?;
        Ok(Self::new(exe))
    }

    /// The child's stderr goes to the file `path` (created, or truncated).
    pub(crate) fn stderr_to(mut self, path: &Path) -> anyhow::Result<Self> {
        self.cmd.stderr(log_file(path)?);
        Ok(self)
    }

    /// The child's stdout goes to the file `path` (created, or truncated).
    pub(crate) fn stdout_to(mut self, path: &Path) -> anyhow::Result<Self> {
        self.cmd.stdout(log_file(path)?);
        Ok(self)
    }

    /// The child gets SIGTERM when this process dies, however it dies (`PR_SET_PDEATHSIG`),
    /// is not started at all when this process died before it could be told, and ignores a
    /// closed terminal's SIGHUP (an ignored signal stays ignored across exec): this process,
    /// which takes SIGHUP as a stop, stops it.
    pub(crate) fn dies_with_parent(mut self) -> Self {
        self.dies_with_parent = true;
        self
    }

    /// The child runs in a process group of its own: Ctrl-C at the terminal (sent to its
    /// foreground process group) reaches only this process, which stops its children in order
    /// (the controller's ramp to standing before the simulator goes).
    pub(crate) fn own_group(mut self) -> Self {
        self.own_group = true;
        self
    }

    /// The child runs on the CPU `cpu` only, when one is given.
    pub(crate) fn pin(mut self, cpu: Option<usize>) -> Self {
        self.cpu = cpu;
        self
    }

    /// The command, for its arguments (and any other stdio) and its start.
    pub(crate) fn command(self) -> Command {
        let Self {
            mut cmd,
            dies_with_parent,
            own_group,
            cpu,
        } = self;
        if !(dies_with_parent || own_group || cpu.is_some()) {
            return cmd;
        }
        // SAFETY: getpid before the fork, no preconditions.
        let parent = unsafe { libc::getpid() };
        // SAFETY: between fork and exec the closure only makes async-signal-safe system calls
        // (prctl, signal, setpgid, getppid, sched_setaffinity) with data on its own stack, and
        // no allocation (its errors are plain errnos).
        unsafe {
            std::os::unix::process::CommandExt::pre_exec(&mut cmd, move || {
                if dies_with_parent {
                    if libc::prctl(
                        libc::PR_SET_PDEATHSIG,
                        libc::SIGTERM as libc::c_ulong,
                        0,
                        0,
                        0,
                    ) != 0
                    {
                        return Err(std::io::Error::last_os_error());
                    }
                    // A closed terminal's SIGHUP reaches the whole process group: the child
                    // ignores it and this process, which takes it as a stop, stops it.
                    libc::signal(libc::SIGHUP, libc::SIG_IGN);
                }
                if own_group && libc::setpgid(0, 0) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                // The parent died before the prctl: do not start an orphan.
                if dies_with_parent && libc::getppid() != parent {
                    return Err(std::io::Error::from_raw_os_error(libc::ESRCH));
                }
                if let Some(cpu) = cpu {
                    let mut set: libc::cpu_set_t = std::mem::zeroed();
                    libc::CPU_SET(cpu, &mut set);
                    if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0
                    {
                        return Err(std::io::Error::last_os_error());
                    }
                }
                Ok(())
            });
        }
        cmd
    }
}

/// The engines this slimdog-sim has (`slimdog-sim engines`): rapier, and mujoco when it was
/// built with the feature.
pub fn sim_engines() -> anyhow::Result<Vec<slimdog_config::Physics>> {
    let out = ChildCommand::of("slimdog-sim")?
        .command()
        .arg("engines")
        .output()
        .context("cannot run `slimdog-sim engines` (build the workspace)")?;
    if !out.status.success() {
        bail!(
            "`slimdog-sim engines` failed ({}): {}",
            out.status,
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    Ok(String::from_utf8_lossy(&out.stdout)
        .lines()
        .filter_map(|l| slimdog_config::Physics::from_name(l.trim()))
        .collect())
}
