//! A PostgreSQL server of the test's own: `initdb` into a temporary
//! folder, `pg_ctl` on a free loopback port, stopped when dropped. The
//! binaries are PostgreSQL's own (Debian keeps them in
//! /usr/lib/postgresql/NN/bin, off PATH; `WETGRIP_PG_BIN` overrides).
//! `initdb` refuses to run as root, so as root the server runs as the
//! `postgres` user (runuser). A test that needs one is
//! `#[ignore = "needs PostgreSQL"]`; a missing binary fails it, with
//! what to install.

use std::path::{Path, PathBuf};
use std::process::Command;

pub struct Postgres {
    pub dir: PathBuf,
    pub port: u16,
    bin: PathBuf,
    stopped: bool,
}

fn bin_dir() -> PathBuf {
    if let Ok(p) = std::env::var("WETGRIP_PG_BIN") {
        return PathBuf::from(p);
    }
    let mut found: Vec<PathBuf> = std::fs::read_dir("/usr/lib/postgresql")
        .map(|d| {
            d.filter_map(|e| e.ok())
                .map(|e| e.path().join("bin"))
                .filter(|p| p.join("initdb").exists())
                .collect()
        })
        .unwrap_or_default();
    found.sort();
    found.pop().unwrap_or_else(|| {
        panic!(
            "this test needs PostgreSQL's server binaries (initdb, pg_ctl): none under \
             /usr/lib/postgresql/*/bin. Install them (Debian: apt-get install postgresql) \
             or set WETGRIP_PG_BIN"
        )
    })
}

fn is_root() -> bool {
    Command::new("id")
        .arg("-u")
        .output()
        .map(|o| String::from_utf8_lossy(&o.stdout).trim() == "0")
        .unwrap_or(false)
}

/// Runs one of PostgreSQL's programs, as `postgres` when we are root.
fn run(bin: &Path, program: &str, args: &[&str]) -> std::process::Output {
    let exe = bin.join(program);
    let mut cmd = if is_root() {
        let mut c = Command::new("runuser");
        c.args(["-u", "postgres", "--"]).arg(&exe);
        c
    } else {
        Command::new(&exe)
    };
    cmd.args(args)
        .output()
        .unwrap_or_else(|e| panic!("cannot run {}: {e}", exe.display()))
}

pub fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

impl Postgres {
    /// A new cluster, started, with trust authentication on loopback for
    /// the user `wetgrip`.
    pub fn start(tag: &str) -> Postgres {
        let bin = bin_dir();
        let dir = std::env::temp_dir().join(format!(
            "wetgrip-pg-{tag}-{}-{}",
            std::process::id(),
            super::uuid_like()
        ));
        std::fs::create_dir_all(&dir).unwrap();
        if is_root() {
            let ok = Command::new("chown")
                .args(["postgres:postgres"])
                .arg(&dir)
                .status()
                .unwrap()
                .success();
            assert!(ok, "chown postgres {}", dir.display());
        }
        let data = dir.join("data");
        let out = run(
            &bin,
            "initdb",
            &[
                "-D",
                data.to_str().unwrap(),
                "-A",
                "trust",
                "-U",
                "wetgrip",
                "-E",
                "UTF8",
                "--no-sync",
            ],
        );
        assert!(
            out.status.success(),
            "initdb failed: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let mut pg = Postgres {
            dir,
            port: 0,
            bin,
            stopped: true,
        };
        pg.start_again();
        pg
    }

    /// Starts the server (again, on its port; a new free one the first
    /// time, or when another process took the port meanwhile).
    pub fn start_again(&mut self) {
        if self.port == 0 {
            self.port = free_port();
        }
        // Between releasing a free port and PostgreSQL binding it, another
        // test's socket may take it.
        for attempt in 0..5 {
            match self.try_start() {
                Ok(()) => return,
                Err(log) if attempt < 4 && log.contains("already in use") => {
                    self.port = free_port();
                }
                Err(log) => panic!("pg_ctl start failed: {log}"),
            }
        }
    }

    fn try_start(&mut self) -> Result<(), String> {
        let data = self.dir.join("data");
        let opts = format!(
            "-p {} -k {} -c listen_addresses=127.0.0.1 -c fsync=off -c max_connections=200",
            self.port,
            self.dir.display()
        );
        let log = self.dir.join("log");
        let out = run(
            &self.bin,
            "pg_ctl",
            &[
                "-D",
                data.to_str().unwrap(),
                "-o",
                &opts,
                "-l",
                log.to_str().unwrap(),
                "-w",
                "start",
            ],
        );
        // Whatever pg_ctl says, a server may be up: Drop stops it.
        self.stopped = false;
        if out.status.success() {
            Ok(())
        } else {
            self.stop_now();
            Err(format!(
                "{}{}",
                String::from_utf8_lossy(&out.stderr),
                std::fs::read_to_string(&log).unwrap_or_default()
            ))
        }
    }

    /// Stops the server (fast: open connections are cut).
    pub fn stop(&mut self) {
        if self.stopped {
            return;
        }
        self.stop_now();
    }

    fn stop_now(&mut self) {
        let data = self.dir.join("data");
        let _ = run(
            &self.bin,
            "pg_ctl",
            &["-D", data.to_str().unwrap(), "-m", "fast", "-w", "stop"],
        );
        self.stopped = true;
    }

    /// The URL of database `name`, created if needed.
    pub fn database(&self, name: &str) -> String {
        let out = run(
            &self.bin,
            "createdb",
            &[
                "-h",
                "127.0.0.1",
                "-p",
                &self.port.to_string(),
                "-U",
                "wetgrip",
                name,
            ],
        );
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(
            out.status.success() || err.contains("already exists"),
            "createdb {name}: {err}"
        );
        format!("postgres://wetgrip@127.0.0.1:{}/{name}", self.port)
    }
}

impl Drop for Postgres {
    fn drop(&mut self) {
        // Unconditionally: a start that timed out may still have come up.
        self.stop_now();
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}
