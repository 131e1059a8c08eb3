"""deploy/slurm/dpnet.sbatch: valid bash, a heterogeneous job, and dpnet command lines the real CLI accepts.

The script runs here end to end with stand-ins for Slurm's `srun` (runs its command, options
dropped) and `scontrol show hostnames` (prints the node list), and a `dpnet` that records its argv
(the real one for `keys generate`; the learner writes endpoints.json as the real one does once bound).
Every recorded argv is parsed with deploy.cli's own parser.
"""
from __future__ import annotations

import json
import os
import re
import stat
import subprocess
import sys
from pathlib import Path

from deploy.cli import build_parser

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "deploy" / "slurm" / "dpnet.sbatch"

FAKE_SRUN = """#!/bin/sh
while [ $# -gt 0 ]; do case "$1" in --*) echo "$1" >> "$FAKE_LOG.srun"; shift;; *) break;; esac; done
exec "$@"
"""
FAKE_SCONTROL = """#!/bin/sh
[ "$1 $2" = "show hostnames" ] || exit 2
echo "$3" | tr ',' '\\n'
"""
FAKE_DPNET = """#!{python}
import json, os, subprocess, sys, time
with open(os.environ["FAKE_LOG"], "a") as f:
    f.write(json.dumps({{"argv": sys.argv[1:], "omp": os.environ.get("OMP_NUM_THREADS")}}) + "\\n")
if sys.argv[1] == "keys":
    sys.exit(subprocess.call([sys.executable, "-m", "deploy.cli", *sys.argv[1:]], cwd={root!r}))
if sys.argv[1] == "learner":
    if os.environ.get("FAKE_LEARNER_EXIT"):
        sys.exit(int(os.environ["FAKE_LEARNER_EXIT"]))
    run = sys.argv[sys.argv.index("--run-dir") + 1]
    time.sleep(0.5)
    open(os.path.join(run, "endpoints.json"), "w").write("{{}}")
    time.sleep(0.5)
"""


def _sbatch_lines() -> list[str]:
    return [line[len("#SBATCH"):].strip() for line in SCRIPT.read_text().splitlines() if line.startswith("#SBATCH")]


def test_script_is_valid_bash():
    out = subprocess.run(["bash", "-n", str(SCRIPT)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr


def test_heterogeneous_job_learner_on_gpu_actors_on_cpu():
    lines = _sbatch_lines()
    assert lines.count("hetjob") == 1
    learner, actors = lines[:lines.index("hetjob")], lines[lines.index("hetjob") + 1:]
    assert "--gres=gpu:1" in learner and "--ntasks=1" in learner
    assert not any(x.startswith("--gres") for x in actors) and any(x.startswith("--ntasks=") for x in actors)
    text = SCRIPT.read_text()
    assert 'scontrol show hostnames "$SLURM_JOB_NODELIST_HET_GROUP_0"' in text
    assert re.search(r"srun --het-group=0 .*\n\s+dpnet learner", text)
    assert re.search(r"srun --het-group=1 .*\n\s+dpnet actor", text)


def _run(tmp_path: Path, env: dict, args: list[str]) -> tuple[subprocess.CompletedProcess, list[dict]]:
    bindir = tmp_path / "bin"
    bindir.mkdir(exist_ok=True)
    for name, body in (("srun", FAKE_SRUN), ("scontrol", FAKE_SCONTROL),
                       ("dpnet", FAKE_DPNET.format(python=sys.executable, root=str(ROOT)))):
        (bindir / name).write_text(body)
        (bindir / name).chmod(stat.S_IRWXU)
    log = tmp_path / "calls.jsonl"
    full = {**os.environ, "PATH": f"{bindir}{os.pathsep}{os.environ['PATH']}", "FAKE_LOG": str(log),
            "SLURM_JOB_ID": "4242", "SLURM_SUBMIT_DIR": str(tmp_path), "SLURM_JOB_NODELIST_HET_GROUP_0": "gpu-node-7",
            "SLURM_CPUS_PER_TASK_HET_GROUP_0": "4", "SLURM_NTASKS_HET_GROUP_1": "8", **env}
    out = subprocess.run(["bash", str(SCRIPT), *args], cwd=tmp_path, env=full, capture_output=True, text=True,
                         timeout=120)
    calls = [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []
    return out, calls


def test_script_runs_keys_then_learner_then_actors_with_parsable_commands(tmp_path):
    config = ROOT / "curricula" / "minihack-room-quick.yaml"
    out, calls = _run(tmp_path, {}, [str(config)])
    assert out.returncode == 0, out.stderr + out.stdout
    assert [c["argv"][0] for c in calls] == ["keys", "learner", "actor"]
    parsed = [build_parser().parse_args(c["argv"]) for c in calls]
    keys, learner, actor = parsed
    run_dir = str(tmp_path / "runs" / "minihack-room-quick-4242")
    assert keys.dir == learner.keys == actor.keys == f"{run_dir}/keys"
    assert learner.bind == "tcp://0.0.0.0:5555" and learner.config == str(config) and learner.run_dir == run_dir
    assert learner.exit_when_done and not learner.resume and learner.threads == 4 and calls[1]["omp"] == "4"
    assert actor.connect == "tcp://gpu-node-7:5555" and calls[2]["omp"] == "1"
    from protocol.auth import load_client_keys, load_server_keys

    assert load_client_keys(actor.keys, "actor").server_public == load_server_keys(learner.keys).public
    srun_opts = (tmp_path / "calls.jsonl.srun").read_text().split()
    assert "--het-group=0" in srun_opts and "--het-group=1" in srun_opts


def test_script_resumes_a_run_with_its_keys(tmp_path):
    run = tmp_path / "runs" / "old-1"
    (run / "keys").mkdir(parents=True)
    assert subprocess.call([sys.executable, "-m", "deploy.cli", "keys", "generate", str(run / "keys")], cwd=ROOT,
                           stdout=subprocess.DEVNULL) == 0
    before = (run / "keys" / "learner.key_secret").read_bytes()
    out, calls = _run(tmp_path, {"DPNET_RESUME": str(run), "DPNET_PORT": "6000"}, [])
    assert out.returncode == 0, out.stderr + out.stdout
    assert [c["argv"][0] for c in calls] == ["learner", "actor"]  # no new keys
    learner, actor = (build_parser().parse_args(c["argv"]) for c in calls)
    assert learner.resume and learner.run_dir == str(run) and learner.config == f"{run}/config.yaml"
    assert learner.bind == "tcp://0.0.0.0:6000" and actor.connect == "tcp://gpu-node-7:6000"
    assert (run / "keys" / "learner.key_secret").read_bytes() == before


def test_script_fails_when_the_learner_dies_before_binding(tmp_path):
    out, calls = _run(tmp_path, {"FAKE_LEARNER_EXIT": "3"}, [str(ROOT / "curricula" / "minihack-room-quick.yaml")])
    assert out.returncode == 1 and "the learner exited" in out.stderr
    assert [c["argv"][0] for c in calls] == ["keys", "learner"]  # no actors started
