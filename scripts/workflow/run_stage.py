#!/usr/bin/python3
"""Runs one stage of one scan for the campaign workflow (called by the Snakefile's rules).

  run_stage.py --results R --scan-id ID --stage NAME --marker M --log L -- COMMAND...

- COMMAND's stdout and stderr go to the log L (truncated first).
- On exit 0 the stage's marker M must exist; it is touched, because a stage whose own skip
  logic found it up to date does not rewrite its marker and Snakemake would otherwise see the
  marker older than its inputs and rerun it forever.
- The job's result goes to R/.workflow/status/<scan>.<stage>.json (exit code, first error line,
  log path, seconds), which `scripts/phenopod` turns into progress lines and failures.csv. The
  status of this stage and of every later stage of the scan is removed first, so a status never
  outlives the upstream result it was computed from.
- Snakemake deletes a job's output before running it, which would throw away the stage's own
  skip decision. So after each success the marker is saved to
  R/.workflow/markers/<scan>.<stage>.json; when the marker is missing at start, the saved copy
  is put back, but only if the stage's log is no newer than the copy (nothing ran the stage
  since). The copy is removed before the stage runs and saved again only after it succeeds,
  so a run killed mid-stage leaves no copy to restore: the stage then redoes its work.
- While COMMAND runs, R/.workflow/status/<scan>.<stage>.running.json says so (start time, host,
  pid, Slurm job id). It is removed once the final status is written, so one that outlives the
  run marks a job that died without a result: SIGKILL of this wrapper, a Slurm memory or time
  limit, a lost node. `scripts/phenopod` turns those into failures once Snakemake is done.
- SIGTERM (Slurm's time limit, scancel, a shutdown) is passed on to COMMAND and reported as such.
- Exits with COMMAND's exit code, so Snakemake marks the job failed (and --keep-going goes on).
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

CHAIN = ["reconstruct", "segment", "phenotype"]


def write_json_atomic(path, data):
    tmp = "%s.tmp.%d" % (path, os.getpid())
    with open(tmp, "w") as f:
        json.dump(data, f, indent=1, sort_keys=True)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


# Why a stage ended by a signal, as far as this wrapper can tell; scripts/phenopod adds Slurm's
# own job state where it has one.
SIGNAL_HINTS = {
    signal.SIGKILL: "SIGKILL: out of memory, or a resource limit",
    signal.SIGTERM: "SIGTERM: time limit, scancel or shutdown",
    signal.SIGINT: "SIGINT: interrupted",
}


def signal_message(signum):
    hint = SIGNAL_HINTS.get(signum)
    return "error: killed by signal %d%s" % (signum, " (%s)" % hint if hint else "")


def first_error_line(lines):
    for line in lines:
        if "error" in line.lower():
            return line.strip()
    for line in reversed(lines):
        if line.strip():
            return line.strip()
    return ""


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--results", required=True)
    ap.add_argument("--scan-id", required=True)
    ap.add_argument("--stage", required=True)
    ap.add_argument("--marker", required=True)
    ap.add_argument("--log", required=True)
    ap.add_argument("command", nargs=argparse.REMAINDER)
    a = ap.parse_args()
    cmd = a.command[1:] if a.command[:1] == ["--"] else a.command

    status_dir = os.path.join(a.results, ".workflow", "status")
    os.makedirs(status_dir, exist_ok=True)
    later = CHAIN[CHAIN.index(a.stage):] if a.stage in CHAIN else [a.stage]
    for stage in later:
        try:
            os.remove(os.path.join(status_dir, "%s.%s.json" % (a.scan_id, stage)))
        except FileNotFoundError:
            pass

    saved_dir = os.path.join(a.results, ".workflow", "markers")
    os.makedirs(saved_dir, exist_ok=True)
    saved = os.path.join(saved_dir, "%s.%s.json" % (a.scan_id, a.stage))
    stage_log = os.path.join(os.path.dirname(a.marker), a.stage + ".log")
    if os.path.exists(saved) and not os.path.exists(a.marker):
        log_mtime = os.path.getmtime(stage_log) if os.path.exists(stage_log) else 0
        if log_mtime <= os.path.getmtime(saved):
            tmp = "%s.tmp.%d.0" % (a.marker, os.getpid())
            shutil.copy2(saved, tmp)
            os.replace(tmp, a.marker)
    try:
        os.remove(saved)
    except FileNotFoundError:
        pass

    os.makedirs(os.path.dirname(a.log) or ".", exist_ok=True)
    started = time.time()
    stderr_lines = []
    running = os.path.join(status_dir, "%s.%s.running.json" % (a.scan_id, a.stage))
    write_json_atomic(running, {
        "scan": a.scan_id, "stage": a.stage, "log_path": a.log, "started": started,
        "host": socket.gethostname(), "pid": os.getpid(),
        "slurm_job_id": os.environ.get("SLURM_JOB_ID", ""),
    })
    proc = None

    def on_sigterm(signum, _frame):
        if proc is None:
            sys.exit(128 + signum)  # before the stage started: the .running file reports it
        if proc.poll() is None:
            proc.send_signal(signum)  # the stage dies; its exit below reports the signal
    signal.signal(signal.SIGTERM, on_sigterm)
    with open(a.log, "w", buffering=1) as log:
        log.write("# %s\n" % " ".join(cmd))
        try:
            proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.PIPE, text=True,
                                    errors="replace")
        except OSError as e:
            log.write("error: cannot start %s: %s\n" % (cmd[0], e))
            stderr_lines.append("error: cannot start %s: %s" % (cmd[0], e))
            code = 1
        else:
            for line in proc.stderr:
                log.write(line)
                stderr_lines.append(line.rstrip("\n"))
            code = proc.wait()
            if code < 0:  # killed by a signal: report it as the shell would
                stderr_lines.append(signal_message(-code))
                log.write(stderr_lines[-1] + "\n")
                code = 128 - code
        if code == 0:
            if os.path.exists(a.marker):
                os.utime(a.marker, None)
                tmp = "%s.tmp.%d" % (saved, os.getpid())
                shutil.copy2(a.marker, tmp)
                os.replace(tmp, saved)
            else:
                msg = "error: %s exited 0 but wrote no marker %s" % (a.stage, a.marker)
                log.write(msg + "\n")
                stderr_lines.append(msg)
                code = 1

    write_json_atomic(os.path.join(status_dir, "%s.%s.json" % (a.scan_id, a.stage)), {
        "scan": a.scan_id, "stage": a.stage, "exit_code": code,
        "first_error_line": first_error_line(stderr_lines) if code else "",
        "log_path": a.log, "seconds": round(time.time() - started, 3),
        "finished": time.time(), "slurm_job_id": os.environ.get("SLURM_JOB_ID", ""),
    })
    os.remove(running)
    return code


if __name__ == "__main__":
    sys.exit(main())
