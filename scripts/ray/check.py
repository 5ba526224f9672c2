#!/usr/bin/env python3
"""The Ray driver against `matfusion batch`, on a local Ray cluster this check starts.

A manifest of 8 small sequences (the shipped sample at several seeds and lengths, and a
copy of it whose mesh is cut short) is run by `matfusion batch --jobs 2` and by
run_batch.py on a local cluster (`ray start --head`, 2 CPUs). While the Ray run goes, the
worker of the longest entry is killed by its pid (SIGKILL) in the middle of its replay:
Ray must retry it, its orphaned replay must die with it, and the result must not change.
Then:
- every good entry's materials (materials.json, albedo.ply) are byte-identical to the
  local batch's; the corrupt one is recorded failed with its reason in both summaries;
- the killed entry took two attempts;
- resuming after an interruption (a finished output removed) redoes only that entry and
  the failed one, the others are reused.
The cluster is stopped at the end, whatever happened; every wait is bounded.

    python check.py --matfusion target/release/matfusion --work target/ray_check
"""

import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
SAMPLE = os.path.join(REPO, "replay", "sample_room")
KILLED = "long"


def fail(msg):
    print(f"ray check: FAILED: {msg}", flush=True)
    sys.exit(1)


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_inputs(work):
    """The manifest: six short entries, a longer one (the one whose worker is killed) and a
    corrupt copy of the sample (its mesh cut to a third)."""
    broken = os.path.join(work, "broken")
    os.makedirs(os.path.join(broken, "results"), exist_ok=True)
    for f in ["cam_params.json", "traj.txt"]:
        shutil.copy(os.path.join(SAMPLE, f), os.path.join(broken, f))
    for i in range(6):
        f = f"results/frame{i:06d}.exr"
        shutil.copy(os.path.join(SAMPLE, f), os.path.join(broken, f))
    with open(os.path.join(SAMPLE, "mesh.ply"), "rb") as f:
        mesh = f.read()
    with open(os.path.join(broken, "mesh.ply"), "wb") as f:
        f.write(mesh[: len(mesh) // 3])
    entries = [{"sequence": SAMPLE, "frames": 4, "seed": s, "name": f"s{s}"} for s in range(1, 7)]
    entries.append({"sequence": SAMPLE, "frames": 24, "seed": 7, "name": KILLED})
    entries.append({"sequence": broken, "frames": 6, "name": "broken"})
    manifest = os.path.join(work, "manifest.json")
    with open(manifest, "w") as f:
        json.dump(entries, f, indent=1)
    return manifest, entries


def read(path, mode="rb"):
    with open(path, mode) as f:
        return f.read()


def alive(pid):
    """True while process `pid` runs (a zombie counts as gone)."""
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("State:"):
                    return "Z" not in line.split()[1]
    except OSError:
        return False
    return False


def wait_for(cond, timeout, what, proc=None, log=None):
    """Polls `cond` until it is true; fails after `timeout` s, or at once when `proc` (the
    driver) has exited (its output, `log`, shown)."""
    t = time.time()
    while time.time() - t < timeout:
        if proc is not None and proc.poll() is not None:
            if log:
                print(read(log, "r")[-4000:], end="")
            fail(f"the driver exited ({proc.returncode}) while waiting for {what}")
        v = cond()
        if v:
            return v
        time.sleep(0.05)
    fail(f"timed out after {timeout:.0f} s waiting for {what}")


def statuses(out):
    s = json.loads(read(os.path.join(out, "batch.json"), "r"))
    return {e["name"]: e for e in s["entries"]}, s


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--matfusion", required=True)
    ap.add_argument("--work", required=True)
    a = ap.parse_args()
    matfusion = os.path.abspath(a.matfusion)
    work = os.path.abspath(a.work)
    shutil.rmtree(work, ignore_errors=True)
    os.makedirs(work)
    manifest, entries = make_inputs(work)
    names = [e["name"] for e in entries]
    good = [n for n in names if n != "broken"]

    local = os.path.join(work, "local")
    r = subprocess.run([matfusion, "batch", manifest, "--out", local, "--jobs", "2"],
                       capture_output=True, text=True, timeout=600)
    if r.returncode != 1:
        fail(f"the local batch should exit 1 (one corrupt entry), got {r.returncode}: {r.stderr}")
    local_rows, _ = statuses(local)

    ray_bin = os.path.join(os.path.dirname(sys.executable), "ray")
    # A cluster on this machine for this check only: no token authentication (the
    # driver and workers are local processes), no usage statistics.
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0", RAY_AUTH_MODE="disabled")
    port = free_port()
    address = f"127.0.0.1:{port}"
    start = subprocess.run(
        [ray_bin, "start", "--head", f"--port={port}", "--num-cpus=2", "--include-dashboard=false",
         "--disable-usage-stats"],
        capture_output=True, text=True, timeout=180, env=env,
    )
    if start.returncode != 0:
        fail(f"ray start: {start.stderr[-2000:]}")
    try:
        out = os.path.join(work, "ray")
        driver = [sys.executable, os.path.join(HERE, "run_batch.py"), manifest, "--out", out,
                  "--matfusion", matfusion, "--address", address, "--timeout", "600"]
        log_path = os.path.join(work, "driver.log")
        log = open(log_path, "w")
        proc = subprocess.Popen(driver, stdout=log, stderr=subprocess.STDOUT, env=env)
        state = os.path.join(out, ".ray")
        # Kill the worker of the long entry while its replay runs (its partial folder exists).
        child = wait_for(lambda: os.path.exists(os.path.join(state, f"{KILLED}.child.pid"))
                         and int(read(os.path.join(state, f"{KILLED}.child.pid"), "r")), 300,
                         f"the replay of {KILLED} to start", proc, log_path)
        wait_for(lambda: any(d.startswith(f"{KILLED}.") for d in os.listdir(os.path.join(out, ".partial")))
                 if os.path.isdir(os.path.join(out, ".partial")) else False, 60,
                 f"{KILLED}'s partial folder", proc, log_path)
        worker = int(read(os.path.join(state, f"{KILLED}.worker.pid"), "r"))
        if not alive(child):
            fail(f"{KILLED}'s replay ended before the worker could be killed: make it longer")
        os.kill(worker, signal.SIGKILL)
        print(f"ray check: killed worker {worker} of {KILLED} (its replay, pid {child}, running)", flush=True)
        wait_for(lambda: not alive(child), 30, f"the orphaned replay {child} to die with its worker")
        try:
            rc = proc.wait(timeout=600)
        except subprocess.TimeoutExpired:
            proc.kill()
            fail("the driver did not finish in 600 s")
        log.close()
        print(read(os.path.join(work, "driver.log"), "r"), end="")
        if rc != 1:
            fail(f"the driver should exit 1 (one corrupt entry), got {rc}")
        rows, summary = statuses(out)
        if (summary["done"], summary["reused"], summary["failed"]) != (7, 0, 1):
            fail(f"expected 7 done, 1 failed: {summary['done']}, {summary['reused']}, {summary['failed']}")
        for n in good:
            for f in ["materials.json", "albedo.ply"]:
                if read(os.path.join(out, n, f)) != read(os.path.join(local, n, f)):
                    fail(f"{n}/{f} differs between the Ray run and the local batch")
        for rs in (rows, local_rows):
            if rs["broken"]["status"] != "failed" or "mesh.ply" not in rs["broken"]["reason"]:
                fail(f"the corrupt entry's record: {rs['broken']}")
        attempts = read(os.path.join(state, f"{KILLED}.attempts"), "r").splitlines()
        if len(attempts) != 2:
            fail(f"{KILLED} should have taken 2 attempts, took {len(attempts)}")
        if any(d.startswith(f"{KILLED}.") for d in os.listdir(os.path.join(out, ".partial"))):
            fail(f"the killed attempt's partial folder of {KILLED} is left in {out}/.partial")
        print(f"ray check: 7 entries byte-identical to the local batch, the corrupt one failed with "
              f"its reason, {KILLED} retried after its worker was killed", flush=True)

        # Resume after an interruption: one finished output gone.
        shutil.rmtree(os.path.join(out, "s3"))
        r = subprocess.run(driver, capture_output=True, text=True, timeout=600, env=env)
        if r.returncode != 1:
            fail(f"the resumed driver should exit 1, got {r.returncode}: {r.stdout}{r.stderr}")
        rows, summary = statuses(out)
        want = {n: ("done" if n == "s3" else "failed" if n == "broken" else "reused") for n in names}
        got = {n: rows[n]["status"] for n in names}
        if got != want:
            fail(f"resume: expected {want}, got {got}")
        if read(os.path.join(out, "s3", "materials.json")) != read(os.path.join(local, "s3", "materials.json")):
            fail("s3 redone differs from the local batch")
        print("ray check: the resumed run redid only the removed entry (and the failed one), reused the rest",
              flush=True)
    finally:
        subprocess.run([ray_bin, "stop", "--force"], capture_output=True, timeout=120, env=env)
    print("ray check: passed")


if __name__ == "__main__":
    main()
