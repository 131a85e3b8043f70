#!/usr/bin/env python3
"""Scale-out figures (README "Scaling out", issue 17): units per second of
one fixed survey job with PostgreSQL and 1 or 2 worker processes (each
pinned to one core with taskset), against SQLite with 2 workers in one
server; and the latency of GET /jobs/{id} polled from the API node while
the workers run.

    cargo build --release --bin wetgrip
    python3 benches/scale_out.py pg1 pg2 sqlite2

PostgreSQL's server binaries must be installed (Debian: postgresql); the
script starts its own server in a temporary folder (as the postgres user
when run as root) on a free port and stops it at the end.
"""
import glob, json, os, shutil, socket, subprocess, sys, tempfile, time, urllib.request, uuid

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BIN = os.environ.get("WETGRIP_BIN", os.path.join(ROOT, "target/release/wetgrip"))
JOB = {"inputs": {"profile": "captif-station-0", "elements": 4000, "spacing_um": 5.0,
                  "slide_mm": 2.0, "velocities_m_s": [1.0, 10.0], "segment_m": 0.6, "patches": 10}}
ROOT_USER = os.geteuid() == 0


def pg_run(program, *args):
    pg_bin = sorted(glob.glob("/usr/lib/postgresql/*/bin"))[-1]
    cmd = ([ "runuser", "-u", "postgres", "--"] if ROOT_USER else []) + [os.path.join(pg_bin, program), *args]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


class Postgres:
    def __init__(self):
        self.dir = tempfile.mkdtemp(prefix="wetgrip-scale-pg-")
        if ROOT_USER:
            shutil.chown(self.dir, "postgres", "postgres")
        s = socket.socket(); s.bind(("127.0.0.1", 0)); self.port = s.getsockname()[1]; s.close()
        pg_run("initdb", "-D", f"{self.dir}/data", "-A", "trust", "-U", "wetgrip", "-E", "UTF8", "--no-sync")
        pg_run("pg_ctl", "-D", f"{self.dir}/data", "-l", f"{self.dir}/log", "-w", "-o",
               f"-p {self.port} -k {self.dir} -c listen_addresses=127.0.0.1", "start")

    def database(self):
        name = "m" + uuid.uuid4().hex[:8]
        pg_run("createdb", "-h", "127.0.0.1", "-p", str(self.port), "-U", "wetgrip", name)
        return f"postgres://wetgrip@127.0.0.1:{self.port}/{name}"

    def stop(self):
        pg_run("pg_ctl", "-D", f"{self.dir}/data", "-m", "fast", "-w", "stop")
        shutil.rmtree(self.dir, ignore_errors=True)


def start(args, log_dir, pin=None):
    cmd = (["taskset", "-c", str(pin)] if pin is not None else []) + [BIN] + args
    log = open(os.path.join(log_dir, uuid.uuid4().hex[:6] + ".log"), "w+")
    return subprocess.Popen(cmd, stderr=log, stdout=subprocess.DEVNULL), log


def address(log):
    for _ in range(300):
        log.seek(0)
        for line in log.read().splitlines():
            if line.startswith("wetgrip listening on "):
                return line.split()[-1]
        time.sleep(0.1)
    raise SystemExit("the API node did not start")


def run(mode, pg, work):
    procs = []
    if mode.startswith("pg"):
        url = pg.database()
        api, log = start(["serve", "--bind", "127.0.0.1:0", "--workers", "0", "--database", url], work)
        procs.append(api)
        base = address(log)
        for i in range(int(mode[2:])):
            procs.append(start(["worker", "--workers", "1", "--database", url], work, pin=i)[0])
    else:
        api, log = start(["serve", "--bind", "127.0.0.1:0", "--workers", mode[len("sqlite"):],
                          "--database", os.path.join(work, uuid.uuid4().hex[:8] + ".db")], work)
        procs.append(api)
        base = address(log)
    time.sleep(1.0)
    req = urllib.request.Request(f"{base}/processes/wet-grip/execution", data=json.dumps(JOB).encode(),
                                 headers={"content-type": "application/json"})
    t0 = time.monotonic()
    with urllib.request.urlopen(req) as r:
        job = r.headers["location"].split("/")[-1]
    latencies = []
    while True:
        t = time.monotonic()
        with urllib.request.urlopen(f"{base}/jobs/{job}", timeout=30) as r:
            st = json.loads(r.read())
        latencies.append(time.monotonic() - t)
        if st["status"] in ("successful", "failed", "dismissed"):
            break
        time.sleep(0.05)
    wall = time.monotonic() - t0
    assert st["status"] == "successful", st
    units = len(urllib.request.urlopen(f"{base}/jobs/{job}/patches.csv").read().decode().splitlines()) - 1
    for p in procs:
        p.terminate()
    for p in procs:
        p.wait()
    latencies.sort()
    p50 = latencies[len(latencies) // 2] * 1e3
    p99 = latencies[min(len(latencies) - 1, int(len(latencies) * 0.99))] * 1e3
    print(f"{mode}: {units} units in {wall:.1f} s = {units / wall:.2f} units/s; "
          f"status poll p50 {p50:.1f} ms, p99 {p99:.1f} ms over {len(latencies)} polls", flush=True)


if __name__ == "__main__":
    modes = sys.argv[1:] or ["pg1", "pg2", "sqlite2"]
    work = tempfile.mkdtemp(prefix="wetgrip-scale-")
    pg = Postgres() if any(m.startswith("pg") for m in modes) else None
    try:
        for m in modes:
            run(m, pg, work)
    finally:
        if pg:
            pg.stop()
        shutil.rmtree(work, ignore_errors=True)
