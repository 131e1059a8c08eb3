"""deploy/k8s: the kustomize base and the GPU overlay, checked offline.

Rendering. CI has no kubectl, so ``render`` below is a small kustomize for exactly the features these
files use: ``resources`` (files and directories), ``configMapGenerator`` / ``secretGenerator`` (files
and literals, kustomize's name-suffix hash and its line-wrapped base64, references in pod specs
renamed), ``generatorOptions.disableNameSuffixHash`` and ``patches`` (strategic merge, by the patch's
own kind and name or a ``target``). Any other kustomization field makes it raise rather than render
something kustomize would not. Where ``kubectl`` or ``kustomize`` is on PATH, a test renders both
trees with it too and requires the same objects, names and hashes included.

Checks: every manifest and both renderings against the Kubernetes OpenAPI schemas
(``kubernetes-validate``, strict: unknown fields fail, for the oldest and newest bundled releases we
name); the Service's ports are ``derive_endpoints("tcp://dpnet-learner:5555")``; every ``--keys`` and
``--config`` path in the containers' commands and probes is a mount of the right Secret or ConfigMap,
whose files, written out as the kubelet would, load with dpnet's own key and config loaders; the
learner's start script picks a new run, ``--resume`` and idle serving by the run directory's state;
and (slow) the learner's script, its probe and an actor's command run for real on loopback with the
rendered Secrets and ConfigMap as their files.
"""
from __future__ import annotations

import base64
import copy
import hashlib
import json
import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Optional

import kubernetes_validate  # the test extra installs it
import pytest
import yaml

from deploy.cli import build_parser, main
from protocol.endpoints import derive_endpoints

ROOT = Path(__file__).resolve().parents[2]
K8S = ROOT / "deploy" / "k8s"
BASE = K8S / "base"
GPU = K8S / "overlays" / "gpu"
SCHEMA_VERSIONS = ("1.29", "1.37")  # oldest Kubernetes we claim, newest the package bundles
KEY_FILES = ("learner.key", "learner.key_secret", "actor.key", "actor.key_secret", "admin.key", "admin.key_secret")

# -- a small kustomize -------------------------------------------------------------------------------------
class KustomizeError(ValueError):
    """A kustomization this renderer does not handle, or a file outside the kustomization root."""


_SUPPORTED = {"apiVersion", "kind", "resources", "configMapGenerator", "secretGenerator", "generatorOptions", "patches"}
# strategic-merge keys of the lists that appear in pod specs (k8s.io/api's patchMergeKey)
_MERGE_KEYS = {"containers": "name", "initContainers": "name", "ephemeralContainers": "name", "volumes": "name",
               "env": "name", "volumeMounts": "mountPath", "ports": "containerPort", "imagePullSecrets": "name",
               "volumeClaimTemplates": None}


def _go_json(value: Any) -> str:
    """``encoding/json.Marshal`` of a map: sorted keys, no spaces, HTML characters escaped."""
    text = json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=False)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026") \
        .replace("\u2028", "\\u2028").replace("\u2029", "\\u2029")


def _suffix(obj: dict) -> str:
    """kustomize's name suffix (api/hasher): sha256 of kind, type and data (the name it looks up is
    always empty), first ten hex digits with 0 1 3 a e mapped to g h k m t."""
    if obj["kind"] == "ConfigMap":
        m = {"kind": "ConfigMap", "name": "", "data": obj.get("data", "")}
        if obj.get("binaryData"):
            m["binaryData"] = obj["binaryData"]
    else:
        m = {"kind": "Secret", "type": obj.get("type", ""), "name": "", "data": obj.get("data", "")}
    digest = hashlib.sha256(_go_json(m).encode()).hexdigest()[:10]
    return digest.translate(str.maketrans("013ae", "ghkmt"))


def _b64(data: bytes) -> str:
    """Base64 the way kustomize's secretGenerator writes it: 70-character lines, each ended by a
    newline once there is more than one line."""
    enc = base64.b64encode(data).decode()
    if len(enc) // 70 + 1 == 1:
        return enc
    return "".join(enc[i:i + 70] + "\n" for i in range(0, len(enc), 70))


def _inside(root: Path, rel: str) -> Path:
    path = (root / rel).resolve()
    if root.resolve() not in (path, *path.parents):
        raise KustomizeError(f"{root}: {rel} is outside the kustomization root (kustomize refuses it)")
    return path


def _generate(root: Path, spec: dict, kind: str) -> dict:
    data: dict[str, str] = {}
    for item in spec.get("files", []):
        key, _, rel = item.rpartition("=")
        path = _inside(root, rel)
        if not path.is_file():
            raise KustomizeError(f"{root}: {kind} {spec['name']}: no file {rel}")
        raw = path.read_bytes()
        data[key or path.name] = _b64(raw) if kind == "Secret" else raw.decode("utf-8")
    for item in spec.get("literals", []):
        key, _, value = item.partition("=")
        data[key] = _b64(value.encode()) if kind == "Secret" else value
    unknown = set(spec) - {"name", "files", "literals", "type", "options"}
    if unknown:
        raise KustomizeError(f"{root}: {kind} generator fields not handled here: {sorted(unknown)}")
    obj: dict[str, Any] = {"apiVersion": "v1", "kind": kind, "metadata": {"name": spec["name"]}, "data": data}
    if kind == "Secret":
        obj["type"] = spec.get("type", "Opaque")
    return obj


def _merge(base: Any, patch: Any, field: str = "") -> Any:
    """Strategic merge of ``patch`` into ``base`` for the fields of pod templates."""
    if isinstance(base, dict) and isinstance(patch, dict):
        if any(k.startswith("$") for k in patch):
            raise KustomizeError(f"patch directive {sorted(k for k in patch if k.startswith('$'))} not handled here")
        out = dict(base)
        for k, v in patch.items():
            if v is None:
                out.pop(k, None)
            elif k in out:
                out[k] = _merge(out[k], v, k)
            else:
                out[k] = copy.deepcopy(v)
        return out
    key = _MERGE_KEYS.get(field)
    if isinstance(base, list) and isinstance(patch, list) and key:
        out = [copy.deepcopy(x) for x in base]
        for item in patch:
            for i, have in enumerate(out):
                if have.get(key) == item.get(key):
                    out[i] = _merge(have, item)
                    break
            else:
                out.append(copy.deepcopy(item))
        return out
    return copy.deepcopy(patch)


def _render(root: Path, seen: tuple[Path, ...] = ()) -> tuple[list[dict], dict[tuple[str, str], str]]:
    root = root.resolve()
    if any(root in (s, *s.parents) for s in seen):  # kustomize: a root may not contain one it came from
        raise KustomizeError(f"cycle: {root} contains the kustomization root it was reached from ({seen})")
    k = yaml.safe_load((root / "kustomization.yaml").read_text())
    unknown = set(k) - _SUPPORTED
    if unknown:
        raise KustomizeError(f"{root}/kustomization.yaml: fields not handled here: {sorted(unknown)}")
    objs: list[dict] = []
    renames: dict[tuple[str, str], str] = {}
    for rel in k.get("resources", []):
        path = (root / rel).resolve()
        if path.is_dir():
            sub, sub_renames = _render(path, (*seen, root))
            objs += sub
            renames.update(sub_renames)
        else:
            _inside(root, rel)
            objs += [d for d in yaml.safe_load_all(path.read_text()) if d]
    hashed = not (k.get("generatorOptions") or {}).get("disableNameSuffixHash", False)
    for field, kind in (("configMapGenerator", "ConfigMap"), ("secretGenerator", "Secret")):
        for spec in k.get(field) or []:
            obj = _generate(root, spec, kind)
            if hashed and not (spec.get("options") or {}).get("disableNameSuffixHash", False):
                name = f"{spec['name']}-{_suffix(obj)}"
                renames[(kind, spec["name"])] = name
                obj["metadata"]["name"] = name
            objs.append(obj)
    for p in k.get("patches") or []:
        if set(p) - {"path", "patch", "target"}:
            raise KustomizeError(f"{root}: patch fields not handled here: {sorted(set(p) - {'path', 'patch', 'target'})}")
        doc = yaml.safe_load(_inside(root, p["path"]).read_text() if "path" in p else p["patch"])
        if isinstance(doc, list):
            raise KustomizeError(f"{root}: JSON6902 patches are not handled here")
        target = p.get("target") or {"kind": doc["kind"], "name": doc["metadata"]["name"]}
        hits = [o for o in objs if o["kind"] == target["kind"] and o["metadata"]["name"] == target["name"]]
        if len(hits) != 1:
            raise KustomizeError(f"{root}: patch {p} matches {len(hits)} objects")
        body = {f: v for f, v in doc.items() if f not in ("apiVersion", "kind")}
        if "target" in p:
            body.get("metadata", {}).pop("name", None)
        merged = _merge(hits[0], body)
        objs[objs.index(hits[0])] = merged
    return objs, renames


def _pod_specs(obj: dict) -> list[dict]:
    spec = obj.get("spec", {})
    if obj["kind"] in ("Deployment", "StatefulSet", "DaemonSet", "ReplicaSet", "Job"):
        return [spec["template"]["spec"]]
    if obj["kind"] == "Pod":
        return [spec]
    return []


def _rename_refs(objs: list[dict], renames: dict[tuple[str, str], str]) -> None:
    """Point pod specs at the generated (suffixed) names, as kustomize's nameReference does."""
    cm = {old: new for (kind, old), new in renames.items() if kind == "ConfigMap"}
    sec = {old: new for (kind, old), new in renames.items() if kind == "Secret"}
    for obj in objs:
        for pod in _pod_specs(obj):
            for vol in pod.get("volumes", []):
                if "secret" in vol:
                    vol["secret"]["secretName"] = sec.get(vol["secret"]["secretName"], vol["secret"]["secretName"])
                if "configMap" in vol:
                    vol["configMap"]["name"] = cm.get(vol["configMap"]["name"], vol["configMap"]["name"])
                for src in vol.get("projected", {}).get("sources", []):
                    for kind, table in (("secret", sec), ("configMap", cm)):
                        if kind in src:
                            src[kind]["name"] = table.get(src[kind]["name"], src[kind]["name"])
            for c in pod.get("containers", []) + pod.get("initContainers", []):
                for ref in c.get("envFrom", []):
                    for kind, table in (("secretRef", sec), ("configMapRef", cm)):
                        if kind in ref:
                            ref[kind]["name"] = table.get(ref[kind]["name"], ref[kind]["name"])
                for env in c.get("env", []):
                    src = env.get("valueFrom", {})
                    for kind, table in (("secretKeyRef", sec), ("configMapKeyRef", cm)):
                        if kind in src:
                            src[kind]["name"] = table.get(src[kind]["name"], src[kind]["name"])
            for s in pod.get("imagePullSecrets", []):
                s["name"] = sec.get(s["name"], s["name"])


def render(root: Path) -> list[dict]:
    """The objects ``kubectl kustomize ROOT`` prints (in kustomization order, not kustomize's)."""
    objs, renames = _render(root)
    _rename_refs(objs, renames)
    return objs


# -- fixtures ------------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def tree(tmp_path_factory) -> Path:
    """A copy of deploy/k8s with keys made by the real `dpnet keys generate`, as README tells the user."""
    dst = tmp_path_factory.mktemp("k8s") / "k8s"
    shutil.copytree(K8S, dst, ignore=shutil.ignore_patterns("*.key", "*.key_secret"))
    assert main(["keys", "generate", str(dst / "base" / "keys")]) == 0
    return dst


@pytest.fixture(scope="module")
def rendered(tree) -> dict[str, list[dict]]:
    return {"base": render(tree), "gpu": render(tree / "overlays" / "gpu")}


def _one(objs: list[dict], kind: str, name: Optional[str] = None) -> dict:
    hits = [o for o in objs if o["kind"] == kind and (name is None or o["metadata"]["name"] == name)]
    assert len(hits) == 1, (kind, name, [o["metadata"]["name"] for o in objs if o["kind"] == kind])
    return hits[0]


def _container(objs: list[dict], kind: str, name: str) -> tuple[dict, dict]:
    pod = _one(objs, kind, name)["spec"]["template"]["spec"]
    assert len(pod["containers"]) == 1
    return pod, pod["containers"][0]


def _flag(argv: list[str], flag: str) -> Optional[str]:
    return argv[argv.index(flag) + 1] if flag in argv else None


# -- the renderer itself -------------------------------------------------------------------------------------
def test_renderer_refuses_what_it_does_not_implement(tmp_path):
    (tmp_path / "kustomization.yaml").write_text("resources: []\nnamePrefix: x-\n")
    with pytest.raises(KustomizeError, match="namePrefix"):
        render(tmp_path)
    (tmp_path / "kustomization.yaml").write_text("configMapGenerator:\n  - name: c\n    files: [../outside.yaml]\n")
    (tmp_path.parent / "outside.yaml").write_text("a: 1\n")
    with pytest.raises(KustomizeError, match="outside the kustomization root"):
        render(tmp_path)


def test_renderer_names_and_base64_match_kustomize(tmp_path):
    # names and data that kubectl kustomize (kustomize v5.5.0) printed for this kustomization
    (tmp_path / "a.txt").write_text("hello <world> & more\n")
    (tmp_path / "kustomization.yaml").write_text(
        "configMapGenerator:\n  - name: c\n    files: [a.txt]\n"
        "secretGenerator:\n  - name: s\n    literals: [k=v]\n  - name: long\n    literals: [k=" + "x" * 100 + "]\n")
    objs = render(tmp_path)
    assert sorted(o["metadata"]["name"] for o in objs) == ["c-mk2f8kc669", "long-tdm88678dm", "s-ftgtgc4t9f"]
    assert _one(objs, "Secret", "s-ftgtgc4t9f")["data"] == {"k": "dg=="}
    assert _one(objs, "Secret", "long-tdm88678dm")["data"]["k"] == (
        "eHh4eHh4eHh4eHh4eHh4eHh4eHh4eHh4eHh4eHh4eHh4eHh4eHh4eHh4eHh4eHh4eHh4eH\n"
        "h4eHh4eHh4eHh4eHh4eHh4eHh4eHh4eHh4eHh4eHh4eHh4eHh4eHh4eHh4eHh4eA==\n")


@pytest.mark.skipif(not (shutil.which("kubectl") or shutil.which("kustomize")), reason="no kubectl or kustomize on PATH")
@pytest.mark.parametrize("which", ["base", "gpu"])
def test_render_equals_real_kustomize(tree, rendered, which):
    root = tree if which == "base" else tree / "overlays" / "gpu"
    cmd = ["kubectl", "kustomize", str(root)] if shutil.which("kubectl") else ["kustomize", "build", str(root)]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    real = [d for d in yaml.safe_load_all(out.stdout) if d]
    key = lambda o: (o["kind"], o["metadata"]["name"])  # noqa: E731
    assert sorted(map(key, real)) == sorted(map(key, rendered[which]))
    mine = {key(o): o for o in rendered[which]}
    for obj in real:
        assert obj == mine[key(obj)], key(obj)


# -- schemas ---------------------------------------------------------------------------------------------------
def _manifests() -> list[Path]:
    return sorted(p for p in K8S.rglob("*.yaml") if p.name != "kustomization.yaml" and p.name != "curriculum.yaml"
                  and p.parent.name != "gpu")


def test_every_manifest_file_is_valid_kubernetes():
    files = _manifests()
    assert {p.name for p in files} == {"service.yaml", "learner.yaml", "actors.yaml"}
    for path in files:
        for doc in yaml.safe_load_all(path.read_text()):
            for version in SCHEMA_VERSIONS:
                kubernetes_validate.validate(doc, version, strict=True)


@pytest.mark.parametrize("which", ["base", "gpu"])
def test_rendered_output_is_valid_kubernetes(rendered, which):
    objs = rendered[which]
    assert sorted(o["kind"] for o in objs) == ["ConfigMap", "Deployment", "Secret", "Secret", "Secret", "Service",
                                               "StatefulSet"]
    for obj in objs:
        for version in SCHEMA_VERSIONS:
            kubernetes_validate.validate(obj, version, strict=True)


def test_the_validator_rejects_a_broken_manifest(rendered):
    sts = copy.deepcopy(_one(rendered["base"], "StatefulSet"))
    sts["spec"]["template"]["spec"]["containers"][0]["volumeMount"] = []  # a typo of volumeMounts
    with pytest.raises(kubernetes_validate.ValidationError):
        kubernetes_validate.validate(sts, SCHEMA_VERSIONS[-1], strict=True)


# -- wiring ------------------------------------------------------------------------------------------------------
def test_service_ports_are_the_derived_endpoints(rendered):
    svc = _one(rendered["base"], "Service", "dpnet-learner")
    ends = vars(derive_endpoints("tcp://dpnet-learner:5555"))
    ports = {p["name"]: p for p in svc["spec"]["ports"]}
    assert {n: f"tcp://{svc['metadata']['name']}:{p['port']}" for n, p in ports.items()} == ends
    _, learner = _container(rendered["base"], "StatefulSet", "dpnet-learner")
    named = {p["name"]: p["containerPort"] for p in learner["ports"]}
    assert {n: named[p["targetPort"]] for n, p in ports.items()} == {n: p["port"] for n, p in ports.items()}
    pod_labels = _one(rendered["base"], "StatefulSet")["spec"]["template"]["metadata"]["labels"]
    assert svc["spec"]["selector"].items() <= pod_labels.items()
    assert _one(rendered["base"], "StatefulSet")["spec"]["serviceName"] == "dpnet-learner"
    _, actor = _container(rendered["base"], "Deployment", "dpnet-actor")
    assert _flag(actor["command"], "--connect") == "tcp://dpnet-learner:5555"


def _learner_script(container: dict) -> str:
    assert container["command"] == ["/bin/sh", "-c"]
    return container["args"][0]


def _map_paths(text: str, root: Path, mounts: list[dict]) -> str:
    """``text`` with every mount path moved below ``root`` (one pass, so that a mount path inside
    ``root`` itself, such as /tmp, is not moved twice)."""
    paths = sorted({m["mountPath"] for m in mounts}, key=len, reverse=True)
    pattern = re.compile("|".join(re.escape(p) + r"(?=/|$|[\s\"'])" for p in paths))
    return pattern.sub(lambda m: str(root) + m.group(0), text)


def _script_argv(script: str, env: dict[str, str], root: Path, mounts: list[dict], files: dict[str, str]) -> list[str]:
    """Run the learner's start script with a stand-in `dpnet` that prints its argv; the mounts live
    under ``root`` (their paths rewritten in the script); ``files`` are written below the runs volume."""
    script = _map_paths(script, root, mounts)
    for m in mounts:
        (root / m["mountPath"].lstrip("/")).mkdir(parents=True, exist_ok=True)
    runs = next(m for m in mounts if m["name"] == "runs")["mountPath"]
    for rel, text in files.items():
        path = root / runs.lstrip("/") / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
    bindir = root / "bin"
    bindir.mkdir(exist_ok=True)
    (bindir / "dpnet").write_text("#!/usr/bin/env python3\nimport json, sys\nprint(json.dumps(sys.argv[1:]))\n")
    (bindir / "dpnet").chmod(0o755)
    out = subprocess.run(["/bin/sh", "-c", script], capture_output=True, text=True, timeout=30,
                         env={**os.environ, **env, "PATH": f"{bindir}{os.pathsep}{os.environ['PATH']}"})
    assert out.returncode == 0, out.stderr
    return [a.replace(str(root), "") for a in json.loads(out.stdout)]


def test_learner_script_starts_resumes_and_idles_by_the_run_directory(rendered, tmp_path):
    pod, learner = _container(rendered["base"], "StatefulSet", "dpnet-learner")
    env = {e["name"]: e["value"] for e in learner["env"]}
    mounts = learner["volumeMounts"]
    runs = next(m["mountPath"] for m in mounts if m["name"] == "runs")
    claim = _one(rendered["base"], "StatefulSet")["spec"]["volumeClaimTemplates"][0]["metadata"]["name"]
    assert claim == "runs"  # the runs mount is the PersistentVolumeClaim template, not an emptyDir
    run = f"{runs}/{env['DPNET_RUN_NAME']}"
    parser = build_parser()

    fresh = parser.parse_args(_script_argv(_learner_script(learner), env, tmp_path / "a", mounts, {}))
    assert fresh.command == "learner" and fresh.bind == "tcp://0.0.0.0:5555"
    assert fresh.runs_root == runs and fresh.run_dir == run and not fresh.resume
    assert fresh.keys == "/etc/dpnet/keys" and fresh.config == "/etc/dpnet/curriculum/curriculum.yaml"
    assert fresh.threads == int(env["DPNET_THREADS"]) and not fresh.insecure and not fresh.exit_when_done

    name = env["DPNET_RUN_NAME"]
    killed = parser.parse_args(_script_argv(_learner_script(learner), env, tmp_path / "b", mounts,
                                            {f"{name}/checkpoints/latest.pt": "x", f"{name}/config.yaml": "x",
                                             f"{name}/summary.json": json.dumps({"state": "stopped"})}))
    assert killed.resume and killed.run_dir == run and killed.config == f"{run}/config.yaml"

    for state in ("finished", "cancelled"):
        done = parser.parse_args(_script_argv(_learner_script(learner), env, tmp_path / state, mounts,
                                              {f"{name}/checkpoints/latest.pt": "x",
                                               f"{name}/summary.json": json.dumps({"state": state})}))
        assert done.config is None and done.run_dir is None and not done.resume and done.keys == "/etc/dpnet/keys"


def _commands(container: dict) -> list[tuple[str, list[str]]]:
    """(what, argv) of the container's dpnet command lines: its command (a shell script's `set --`
    line for the learner, its environment filled in) and each probe."""
    out = []
    if container["command"][:2] == ["/bin/sh", "-c"]:
        env = {e["name"]: e["value"] for e in container.get("env", [])}
        for line in _learner_script(container).splitlines():
            if line.strip().startswith("set -- dpnet"):
                argv = shlex.split(line.strip())[3:]  # after "set -- dpnet"
                out.append(("command", [env.get(a[2:-1], a) if a.startswith("${") else a for a in argv]))
    else:
        out.append(("command", container["command"][1:]))
    for probe in ("startupProbe", "readinessProbe", "livenessProbe"):
        if probe in container:
            out.append((probe, container[probe]["exec"]["command"][1:]))
    return out


def _materialise(objs: list[dict], pod: dict, container: dict, root: Path) -> None:
    """Write each Secret / ConfigMap volume's files where the kubelet would, below ``root``."""
    volumes = {v["name"]: v for v in pod["volumes"]}
    for m in container["volumeMounts"]:
        vol = volumes.get(m["name"], {})
        target = root / m["mountPath"].lstrip("/")
        target.mkdir(parents=True, exist_ok=True)
        if "secret" in vol:
            for k, v in _one(objs, "Secret", vol["secret"]["secretName"])["data"].items():
                (target / k).write_bytes(base64.b64decode(v))
                (target / k).chmod(0o600)
        elif "configMap" in vol:
            for k, v in _one(objs, "ConfigMap", vol["configMap"]["name"])["data"].items():
                (target / k).write_text(v)


@pytest.mark.parametrize("which", ["base", "gpu"])
def test_keys_and_curriculum_are_mounted_where_the_commands_read_them(rendered, which, tmp_path):
    from curricula.loader import check_tasks, load_config
    from protocol.auth import load_client_keys, load_server_keys

    objs = rendered[which]
    seen = {}
    for kind, name in (("StatefulSet", "dpnet-learner"), ("Deployment", "dpnet-actor")):
        pod, c = _container(objs, kind, name)
        root = tmp_path / name
        _materialise(objs, pod, c, root)
        mounts = {m["mountPath"]: m for m in c["volumeMounts"]}
        for what, argv in _commands(c):
            args = build_parser().parse_args(argv)
            assert args.keys in mounts and mounts[args.keys].get("readOnly"), (name, what, args.keys)
            keydir = str(root / args.keys.lstrip("/"))
            if args.command == "learner":
                seen["server"] = load_server_keys(keydir)
                assert not os.path.exists(os.path.join(keydir, "admin.key_secret"))
            elif args.command == "actor":
                seen["actor"] = load_client_keys(keydir, "actor")
                assert not os.path.exists(os.path.join(keydir, "learner.key_secret"))
            else:
                assert args.command == "status" and what.endswith("Probe")
                assert args.learner == "tcp://127.0.0.1:5555" and args.timeout < c[what]["timeoutSeconds"]
                seen["admin"] = load_client_keys(keydir, "admin")
                assert not os.path.exists(os.path.join(keydir, "learner.key_secret"))
        if name == "dpnet-learner":
            config = "/etc/dpnet/curriculum/curriculum.yaml"
            assert config in _learner_script(c)
            assert os.path.dirname(config) in mounts
            path = str(root / config.lstrip("/"))
            check_tasks(load_config(path), path)
            assert Path(path).read_text() == (BASE / "curriculum.yaml").read_text()
    server = seen["server"]
    assert seen["actor"].server_public == seen["admin"].server_public == server.public
    assert server.clients == {seen["actor"].public: "actor", seen["admin"].public: "admin"}


def test_gpu_overlay_adds_one_gpu_and_the_cuda_image_to_the_learner_only(rendered):
    _, base = _container(rendered["base"], "StatefulSet", "dpnet-learner")
    pod, gpu = _container(rendered["gpu"], "StatefulSet", "dpnet-learner")
    assert gpu["resources"]["limits"]["nvidia.com/gpu"] == 1 and "nvidia.com/gpu" not in base["resources"].get("limits", {})
    assert base["image"] == "dpnet:latest" and gpu["image"] == "dpnet:cuda"
    assert {t["key"] for t in pod["tolerations"]} == {"nvidia.com/gpu"}
    # the rest of the learner is the base's, merged and not replaced
    assert {k: v for k, v in gpu.items() if k not in ("image", "resources")} == \
        {k: v for k, v in base.items() if k not in ("image", "resources")}
    assert gpu["resources"]["requests"] == base["resources"]["requests"]
    _, actor = _container(rendered["gpu"], "Deployment", "dpnet-actor")
    assert actor["image"] == "dpnet:latest" and "nvidia.com/gpu" not in json.dumps(actor)


def test_keys_are_git_ignored():
    out = subprocess.run(["git", "check-ignore", "-q", "deploy/k8s/base/keys/learner.key_secret"], cwd=ROOT)
    assert out.returncode == 0, "deploy/k8s/base/keys/*.key_secret must be ignored by git"


# -- the pods' commands, run here ------------------------------------------------------------------------------
def _free_port() -> int:
    for _ in range(100):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port < 60000:
            ok = True
            for off in range(4):
                with socket.socket() as probe:
                    try:
                        probe.bind(("127.0.0.1", port + off))
                    except OSError:
                        ok = False
            if ok:
                return port
    raise RuntimeError("no four free ports")


@pytest.mark.slow
def test_pod_commands_run_the_learner_its_probe_and_an_actor(rendered, tmp_path):
    """The learner's start script, the readiness probe and an actor's command, as written in the
    rendered manifests, on loopback: paths mapped into tmp_path, the Service name and port mapped to
    127.0.0.1 and a free port, the keys and curriculum written from the rendered Secrets / ConfigMap."""
    objs = rendered["base"]
    port = _free_port()
    lpod, learner = _container(objs, "StatefulSet", "dpnet-learner")
    apod, actor = _container(objs, "Deployment", "dpnet-actor")
    _materialise(objs, lpod, learner, tmp_path)
    _materialise(objs, apod, actor, tmp_path / "actor")

    def local(text: str, root: Path, mounts: list[dict]) -> str:
        text = _map_paths(text, root, mounts)
        return (text.replace("tcp://0.0.0.0:5555", f"tcp://127.0.0.1:{port}")
                .replace("tcp://127.0.0.1:5555", f"tcp://127.0.0.1:{port}")
                .replace("tcp://dpnet-learner:5555", f"tcp://127.0.0.1:{port}"))

    bindir = tmp_path / "bin"
    bindir.mkdir()
    (bindir / "dpnet").write_text(f"#!/bin/sh\nexec {shlex.quote(sys.executable)} -m deploy.cli \"$@\"\n")
    (bindir / "dpnet").chmod(0o755)
    env = {**os.environ, "PATH": f"{bindir}{os.pathsep}{os.environ['PATH']}", "PYTHONPATH": str(ROOT),
           **{e["name"]: e["value"] for e in learner["env"]}}
    script = local(_learner_script(learner), tmp_path, learner["volumeMounts"])
    probe = [local(a, tmp_path, learner["volumeMounts"]) for a in learner["readinessProbe"]["exec"]["command"]]
    status_json = probe + ["--json"]
    aenv = {**env, "POD_NAME": "dpnet-actor-test", "TMPDIR": str(tmp_path / "actor" / "tmp")}
    acmd = [local(a, tmp_path / "actor", actor["volumeMounts"]).replace("$(POD_NAME)", aenv["POD_NAME"])
            for a in actor["command"]] + ["--envs", "2"]
    lp = subprocess.Popen(["/bin/sh", "-c", script], cwd=ROOT, env=env, stdout=subprocess.DEVNULL,
                          stderr=open(tmp_path / "learner.err", "wb"), start_new_session=True)
    ap = None
    try:
        deadline = time.monotonic() + 120
        while subprocess.run(probe, env=env, cwd=ROOT, capture_output=True, timeout=60).returncode != 0:
            assert lp.poll() is None, (tmp_path / "learner.err").read_text()[-3000:]
            assert time.monotonic() < deadline, "the learner never answered its readiness probe"
            time.sleep(1)
        ap = subprocess.Popen(acmd, cwd=ROOT, env=aenv, stdout=subprocess.DEVNULL,
                              stderr=open(tmp_path / "actor.err", "wb"), start_new_session=True)
        deadline = time.monotonic() + 120
        while True:
            out = subprocess.run(status_json, env=env, cwd=ROOT, capture_output=True, text=True, timeout=60)
            assert out.returncode == 0, out.stderr
            meta = json.loads(out.stdout)
            cur = meta.get("current") or {}
            if any(a.get("alive") for a in meta.get("actors", [])) and cur.get("env_steps", 0) > 0:
                break
            assert ap.poll() is None, (tmp_path / "actor.err").read_text()[-3000:]
            assert time.monotonic() < deadline, f"no actor trained: {meta}"
            time.sleep(1)
        run = tmp_path / "var/lib/dpnet/runs" / env["DPNET_RUN_NAME"]
        assert (run / "config.yaml").is_file() and cur["run_id"]
        # a wrong admin key is refused: the probe fails rather than passing without authentication
        wrong = tmp_path / "wrong"
        assert main(["keys", "generate", str(wrong)]) == 0
        bad = [str(wrong) if a.endswith("/etc/dpnet/admin") else a for a in probe]
        bad[bad.index("--timeout") + 1] = "2"
        assert subprocess.run(bad, env=env, cwd=ROOT, capture_output=True, timeout=60).returncode == 1
    finally:
        for p in (ap, lp):
            if p is not None and p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
        for p in (ap, lp):
            if p is not None:
                try:
                    p.wait(60)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait()
    assert lp.returncode == 0, (tmp_path / "learner.err").read_text()[-3000:]
    # the stopped learner's probe fails: the liveness probe would restart it
    assert subprocess.run(probe[:-2] + ["--timeout", "1"], env=env, cwd=ROOT, capture_output=True,
                          timeout=60).returncode == 1
    summary = json.loads((tmp_path / "var/lib/dpnet/runs" / env["DPNET_RUN_NAME"] / "summary.json").read_text())
    assert summary["state"] == "stopped" and summary["env_steps"] > 0
