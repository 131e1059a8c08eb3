"""The Dockerfile installs what README's "Install" says, and fits the Kubernetes manifests.

No Docker engine runs here, so the image is not built; these checks read the files. The install
commands are compared after dropping the options that only say where pip looks and how
(``--index-url URL``: the CPU or CUDA torch wheels; ``--no-cache-dir``, ``-q``): the packages, pins,
extras and the editable install must be README's, in README's order.
"""
from __future__ import annotations

import fnmatch
import re
import shlex
from pathlib import Path

import yaml

from protocol.endpoints import derive_endpoints

ROOT = Path(__file__).resolve().parents[2]
WHERE_ONLY = {"--index-url": 1, "-i": 1, "--extra-index-url": 1, "--no-cache-dir": 0, "-q": 0, "--quiet": 0}


def _instructions(text: str) -> list[tuple[str, str]]:
    """(INSTRUCTION, arguments) of a Dockerfile, continuation lines joined, comments dropped."""
    out, buf = [], ""
    for raw in text.splitlines():
        line = raw.strip()
        if not buf and (not line or line.startswith("#")):
            continue
        if line.startswith("#"):
            continue
        if line.endswith("\\"):
            buf += line[:-1] + " "
            continue
        buf += line
        word, _, rest = buf.partition(" ")
        out.append((word.upper(), rest.strip()))
        buf = ""
    return out


def _pip_installs(commands: list[str]) -> list[list[str]]:
    """The arguments after ``pip install`` of each shell command, without the where-only options."""
    out = []
    for cmd in commands:
        lex = shlex.shlex(cmd, posix=True, punctuation_chars=True)
        lex.whitespace_split, lex.commenters = True, "#"
        parts: list[list[str]] = [[]]
        for tok in lex:
            if tok in ("&&", ";", "||", "|"):
                parts.append([])
            else:
                parts[-1].append(tok)
        for words in parts:
            if words[:1] in (["python3"], ["python"]) and words[1:3] == ["-m", "pip"]:
                words = words[2:]
            if words[:2] != ["pip", "install"]:
                continue
            args, i = [], 2
            while i < len(words):
                if words[i] in WHERE_ONLY:
                    i += 1 + WHERE_ONLY[words[i]]
                    continue
                args.append(words[i])
                i += 1
            out.append(args)
    return out


def _readme_install() -> list[str]:
    text = (ROOT / "README.md").read_text()
    section = text.split("\n## Install\n", 1)[1].split("\n## ", 1)[0]
    return [line.strip() for line in section.splitlines() if line.startswith("    ") and line.strip()]


def _dockerfile() -> list[tuple[str, str]]:
    return _instructions((ROOT / "Dockerfile").read_text())


def test_dockerfile_installs_readmes_install_commands():
    readme = _pip_installs(_readme_install())
    docker = _pip_installs([args for ins, args in _dockerfile() if ins == "RUN"])
    assert readme == [["torch==2.13.0"], ["-e", ".[test]"]]  # what this test was written against
    assert docker == readme


def test_torch_comes_from_the_index_build_argument():
    ins = _dockerfile()
    args = dict(a.split("=", 1) for i, a in ins if i == "ARG" and "=" in a)
    assert args["BASE"] == "python:3.11-slim"
    assert args["TORCH_INDEX"] == "https://download.pytorch.org/whl/cpu"
    assert ins[0] == ("ARG", "BASE=python:3.11-slim") and ("FROM", "${BASE} AS runtime-base") in ins
    torch_run = [a for i, a in ins if i == "RUN" and "torch==" in a]
    assert len(torch_run) == 1 and '--index-url "${TORCH_INDEX}"' in torch_run[0]
    # the CI script installs the same torch (its CPU file here)
    assert "pip install -q torch==2.13.0" in (ROOT / ".ci" / "run").read_text()
    # the documented CUDA build names build arguments that exist
    for doc in (ROOT / "README.md", ROOT / "deploy" / "k8s" / "overlays" / "gpu" / "kustomization.yaml"):
        for name in re.findall(r"--build-arg (\w+)=", doc.read_text()):
            assert name in args, (doc, name)


def test_image_user_ports_and_paths_fit_the_manifests():
    ins = _dockerfile()
    assert ("USER", "10001:10001") in ins
    exposed = {int(p) for i, a in ins if i == "EXPOSE" for p in a.split()}
    ends = derive_endpoints("tcp://dpnet-learner:5555")
    assert exposed == {int(e.rsplit(":", 1)[1]) for e in vars(ends).values()}
    for name in ("learner.yaml", "actors.yaml"):
        doc = yaml.safe_load((ROOT / "deploy" / "k8s" / "base" / name).read_text())
        ctx = doc["spec"]["template"]["spec"]["securityContext"]
        assert (ctx["runAsUser"], ctx["runAsGroup"]) == (10001, 10001)
        assert doc["spec"]["template"]["spec"]["containers"][0]["image"] == "dpnet:latest"
    assert ("ENTRYPOINT", '["dpnet"]') in ins


def test_dockerignore_keeps_keys_and_runs_out_of_the_image():
    patterns = [p.strip() for p in (ROOT / ".dockerignore").read_text().splitlines()
                if p.strip() and not p.startswith("#")]

    def ignored(path: str) -> bool:
        return any(fnmatch.fnmatch(path, p.rstrip("/")) or fnmatch.fnmatch(path, p.rstrip("/") + "/*")
                   or (p.startswith("**/") and fnmatch.fnmatch(path.rsplit("/", 1)[-1], p[3:]))
                   for p in patterns)

    for path in ("deploy/k8s/base/keys/learner.key_secret", "deploy/k8s/base/keys/actor.key",
                 "runs/x/checkpoints/latest.pt", ".git/HEAD", "somewhere/admin.key_secret"):
        assert ignored(path), path
    for path in ("pyproject.toml", "README.md", "deploy/cli.py", "curricula/minihack-room-quick.yaml",
                 "deploy/k8s/base/keys/.gitignore"):
        assert not ignored(path), path
