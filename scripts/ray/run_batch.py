#!/usr/bin/env python3
"""Run a `matfusion batch` manifest on a Ray cluster: one replay per Ray task.

Each task runs `matfusion --threads C batch MANIFEST --out OUT --only NAME` on the node Ray
gives it (C = --cpus-per-task, the task's CPU request), so a sequence is processed exactly
as `matfusion batch` processes it: the same content hash and reuse of finished runs, the
same atomic output folder OUT/NAME/, the same line in OUT/.rows/NAME.json. When every task
has ended, `matfusion batch MANIFEST --out OUT --summarize` writes OUT/batch.json and
OUT/batch.csv from those lines. The materials are byte-identical to a local batch of the
same manifest (a replay depends on its inputs and seed only, not on threads or machine).

MANIFEST, OUT and the matfusion binary must be at the same paths on every node (a shared
file system). A task whose worker is lost (the process killed, the node gone) is retried
by Ray (--max-retries); the replay it left behind dies with its worker (PR_SET_PDEATHSIG)
and its partial folder is removed by the next run of that entry.

Per entry, OUT/.ray/ keeps NAME.attempts (one line per attempt: host, worker pid, time),
NAME.worker.pid and NAME.child.pid (the current attempt's worker and replay processes) and
NAME.log (the replay's output).

    python run_batch.py MANIFEST --out OUT --matfusion /shared/bin/matfusion \\
        [--address auto] [--cpus-per-task 1] [--max-retries 3]

Exit status: 0 when every entry is done or reused, 1 when some failed (their reasons are in
OUT/batch.json), 2 on a usage or cluster error.
"""

import argparse
import ctypes
import json
import os
import signal
import socket
import subprocess
import sys
import time

import ray

PR_SET_PDEATHSIG = 1


def _die_with_parent():
    """In the replay's process before exec: be killed when the Ray worker dies."""
    try:
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except OSError:
        pass  # not Linux: the next run of the entry removes what is left


def _write(path, text):
    tmp = f"{path}.{os.getpid()}.tmp"
    with open(tmp, "w") as f:
        f.write(text)
    os.replace(tmp, path)


@ray.remote
def run_entry(matfusion, manifest, out, name, cpus):
    """One manifest entry as a Ray task: returns (name, status, attempt, host)."""
    state = os.path.join(out, ".ray")
    os.makedirs(state, exist_ok=True)
    host = socket.gethostname()
    with open(os.path.join(state, f"{name}.attempts"), "a") as f:
        f.write(f"{host} {os.getpid()} {time.time():.3f}\n")
    with open(os.path.join(state, f"{name}.attempts")) as f:
        attempt = sum(1 for _ in f)
    _write(os.path.join(state, f"{name}.worker.pid"), f"{os.getpid()}\n")
    cmd = [matfusion, "--threads", str(cpus), "batch", manifest, "--out", out, "--only", name]
    with open(os.path.join(state, f"{name}.log"), "a") as log:
        child = subprocess.Popen(
            cmd, stdout=log, stderr=subprocess.STDOUT, preexec_fn=_die_with_parent
        )
        _write(os.path.join(state, f"{name}.child.pid"), f"{child.pid}\n")
        rc = child.wait()
    row_path = os.path.join(out, ".rows", f"{name}.json")
    try:
        with open(row_path) as f:
            row = json.load(f)
    except (OSError, ValueError):
        raise RuntimeError(f"{name}: matfusion exited with {rc} and recorded no result ({row_path})")
    return name, row["status"], attempt, host


def matfusion_names(matfusion, manifest, out):
    """The manifest's entry names, as matfusion resolves them."""
    res = subprocess.run(
        [matfusion, "batch", manifest, "--out", out, "--list"],
        capture_output=True, text=True, timeout=120,
    )
    if res.returncode != 0:
        raise SystemExit(f"run_batch: {manifest}: {res.stderr.strip() or res.stdout.strip()}")
    return [json.loads(line)["name"] for line in res.stdout.splitlines() if line.strip()]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("manifest", help="the manifest (JSON or CSV), on a path every node sees")
    ap.add_argument("--out", required=True, help="output folder, on a path every node sees")
    ap.add_argument("--matfusion", required=True, help="the matfusion binary, on a path every node sees")
    ap.add_argument("--address", default=None,
                    help="Ray cluster address (`auto`, HOST:PORT or ray://...); default a local cluster")
    ap.add_argument("--cpus-per-task", type=int, default=1, help="CPU request of each task (its replay's threads)")
    ap.add_argument("--max-retries", type=int, default=3, help="retries of a task whose worker is lost")
    ap.add_argument("--timeout", type=float, default=3600.0, help="seconds to wait for all tasks")
    a = ap.parse_args()
    manifest = os.path.abspath(a.manifest)
    out = os.path.abspath(a.out)
    matfusion = os.path.abspath(a.matfusion)
    os.makedirs(out, exist_ok=True)
    names = matfusion_names(matfusion, manifest, out)
    # This run's results only: a line left by an earlier run is not taken for this one's.
    for n in names:
        for p in (os.path.join(out, ".rows", f"{n}.json"), os.path.join(out, ".ray", f"{n}.attempts")):
            if os.path.exists(p):
                os.remove(p)

    try:
        ray.init(address=a.address, include_dashboard=False, log_to_driver=False)
    except Exception as e:  # the cluster is unreachable or refuses the connection
        print(f"run_batch: cannot connect to the Ray cluster ({a.address or 'local'}): {e}", file=sys.stderr)
        return 2
    start = time.time()
    task = run_entry.options(num_cpus=a.cpus_per_task, max_retries=a.max_retries, retry_exceptions=False)
    pending = {
        task.remote(matfusion, manifest, out, n, a.cpus_per_task): n for n in names
    }
    done = 0
    while pending:
        left = a.timeout - (time.time() - start)
        if left <= 0:
            print(f"run_batch: {len(pending)} tasks still running after {a.timeout:.0f} s; "
                  "they are recorded as failed", file=sys.stderr)
            for ref in pending:
                ray.cancel(ref, force=True)
            break
        ready, _ = ray.wait(list(pending), num_returns=1, timeout=min(left, 5.0))
        for ref in ready:
            name = pending.pop(ref)
            done += 1
            try:
                _, status, attempt, host = ray.get(ref)
                retried = f", attempt {attempt}" if attempt > 1 else ""
                print(f"[{done}/{len(names)}] {name}: {status} on {host}{retried}", flush=True)
            except Exception as e:  # lost beyond its retries, or no result recorded
                print(f"[{done}/{len(names)}] {name}: FAILED: {e}", flush=True)
    cpus = int(ray.cluster_resources().get("CPU", 1))
    ray.shutdown()
    jobs = max(1, cpus // max(1, a.cpus_per_task))
    res = subprocess.run(
        [matfusion, "--threads", str(a.cpus_per_task), "batch", manifest, "--out", out,
         "--summarize", "--jobs", str(jobs)],
        capture_output=True, text=True, timeout=120,
    )
    sys.stdout.write(res.stdout)
    if res.returncode != 0:
        sys.stderr.write(res.stderr)
        return 2
    with open(os.path.join(out, "batch.json")) as f:
        summary = json.load(f)
    print(f"run_batch: {summary['done']} done, {summary['reused']} reused, {summary['failed']} failed "
          f"in {time.time() - start:.1f} s on {cpus} CPUs; {os.path.join(out, 'batch.json')}")
    return 1 if summary["failed"] else 0


if __name__ == "__main__":
    sys.exit(main())
