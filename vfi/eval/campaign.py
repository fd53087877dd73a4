"""`vfi campaign`: policies x socket types x conditions x episodes, paired,
on a local process pool or a Ray cluster.

A campaign is a set of trials (one per policy, socket type and condition),
each exactly what `vfi trial` would run and with the same records and resume
key, in ``OUT/CONDITION/POLICY_SOCKET.jsonl``. Every policy sees the same
episode seeds in the same condition (episode ``i`` uses ``seed + i``), so any
two policies can be compared episode by episode (`vfi report`).

Only the driver writes: a worker (a pool process or a Ray task) builds its
environments once, runs one episode per call and returns its record, which
has no side effect but itself. The driver appends each record through
:mod:`vfi.results` as it arrives, so a killed driver loses only the
episodes in flight and a re-run of the same command runs exactly those. A
worker that dies has its episodes re-run in a fresh pool (Ray retries its
tasks itself); an episode is written once, when its record arrives. The
calibration is read once, by the driver (``prepare``), and each episode's
unit carries it as data: a worker reads no calibration file (a Ray worker
runs in the directory its cluster was started in, and would find another).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import re
import socket
import threading
import time
import types
import typing
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Literal

from vfi.config import check_range, parse_perturb
from vfi.errors import InputError
from vfi.eval.trial import (
    EpisodeJob,
    RunOptions,
    TrialConfig,
    check_force_limit,
    episode_job,
    prepare,
    run_episode,
    summarize,
    summary_table,
)
from vfi.results import ResultsWriter, read_records

DEFAULT_CONDITION = "default"
"""Name (and directory) of the condition that adds no perturbation."""


@dataclass
class Campaign(RunOptions):
    """A paired comparison: every policy on every socket type in every
    condition, on the same episode seeds. A TOML file (--config) may hold any
    of these fields; options given on the command line override it."""

    policies: list[str] = field(default_factory=lambda: ["vision-only", "vision-approach"])
    """Policies to compare (see policies.POLICIES), or package.module:Class for your own."""
    sockets: list[str] = field(default_factory=lambda: ["hdmi"])
    """Target connector types."""
    episodes: int = 10
    """Episodes per policy, socket type and condition (1 to 100000)."""
    condition: list[str] = field(default_factory=list)
    """Conditions, each a space-separated set of KEY=VALUE on top of --perturb
    ('default' for none). Neither --condition nor --sweep: the one default condition."""
    sweep: list[str] = field(default_factory=list)
    """KEY=V1,V2,...: one condition per magnitude of KEY (each sweep on its own,
    on top of --perturb)."""
    workers: int = 1
    """Episodes run at once (1 to 64): local processes, or Ray tasks in flight."""
    backend: Literal["process", "ray"] = "process"
    """'process': a local process pool; 'ray': Ray tasks (pip install -e '.[ray]')."""
    ray_address: str | None = None
    """Ray cluster to join: HOST:PORT of its head, or 'auto' for the one `ray
    start --head` started on this machine (checked to answer before anything
    is written); none starts a private local one for this campaign, whatever
    RAY_ADDRESS or an earlier `ray start` left behind."""
    out: str = "out/campaign"
    """Output directory (one results file per trial; a re-run resumes)."""
    config: str | None = None
    """TOML file holding any of the fields above."""


FIELDS = tuple(f.name for f in dataclasses.fields(Campaign) if f.name != "config")


def _toml_mismatch(hint, v) -> str | None:
    """What a TOML value ``v`` of a field typed ``hint`` should have been, or
    None if it is that: the command line's types, a bool being no number."""
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin is Literal:
        return None if v in args else "one of " + ", ".join(map(repr, args))
    if origin is list:
        return None if isinstance(v, list) and all(isinstance(x, str) for x in v) else "a list of strings"
    if origin is types.UnionType:
        # X | None: TOML has no null, so a value given must be an X.
        (hint,) = [a for a in args if a is not type(None)]
        return _toml_mismatch(hint, v)
    number = isinstance(v, int | float) and not isinstance(v, bool)
    if hint is bool:
        return None if isinstance(v, bool) else "true or false"
    if hint is int:
        return None if number and isinstance(v, int) else "an integer"
    if hint is float:
        return None if number else "a number"
    if hint is str:
        return None if isinstance(v, str) else "a string"
    raise TypeError(f"Campaign field of type {hint}: no TOML check for it")


def load_defaults(path: str) -> Campaign:
    """The campaign a TOML file describes, checked as the command line would
    be: an unknown key, or a value not of its field's type (a ``backend``
    other than process or ray, a ``force_limit`` that is not a number), is an
    InputError naming the key; the values themselves are checked with the
    command line's options (:func:`check`)."""
    import tomllib

    if not os.path.isfile(path):
        raise InputError(f"--config {path!r} does not exist")
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as e:
        raise InputError(f"--config {path}: not a TOML file ({e})") from None
    unknown = sorted(set(data) - set(FIELDS))
    if unknown:
        raise InputError(f"--config {path}: unknown field {unknown[0]!r}; fields: {', '.join(FIELDS)}")
    hints = typing.get_type_hints(Campaign)
    for k, v in data.items():
        want = _toml_mismatch(hints[k], v)
        if want:
            raise InputError(f"--config {path}: {k} must be {want}, not {v!r}")
    return dataclasses.replace(Campaign(), **data, config=path)


def conditions(c: Campaign) -> list[tuple[str, list[str]]]:
    """(name, perturbations) of every condition, in the order given; an
    InputError for a malformed sweep, a condition named twice, a sweep that
    repeats a value (``0.5,0.50``), or two conditions that are the same cell."""
    out: list[tuple[str, list[str]]] = []
    for cond in c.condition:
        extra = [] if cond.strip() == DEFAULT_CONDITION else cond.split()
        out.append((" ".join(extra) or DEFAULT_CONDITION, extra))
    for sw in c.sweep:
        key, sep, values = sw.partition("=")
        vals = [v for v in values.split(",") if v]
        if not sep or not key or not vals:
            raise InputError(f"--sweep {sw!r}: must be KEY=V1,V2,... (e.g. grasp_slip=0,0.25,0.5)")
        seen: dict[str, str] = {}
        for v in vals:
            value = repr(getattr(parse_perturb([f"{key}={v}"]), key.strip()))
            if value in seen:
                raise InputError(f"--sweep {sw!r}: {key} takes the value {seen[value]} twice ({seen[value]!r} and {v!r})")
            seen[value] = v
        out += [(f"{key}={v}", [f"{key}={v}"]) for v in vals]
    out = out or [(DEFAULT_CONDITION, [])]
    names = [n for n, _ in out]
    dup = sorted({n for n in names if names.count(n) > 1})
    if dup:
        raise InputError(f"condition {dup[0]!r} given more than once")
    cells: dict[str, str] = {}
    for name, extra in out:
        cell = json.dumps(parse_perturb(c.perturb + extra).to_dict())
        if cell in cells:
            raise InputError(f"conditions {cells[cell]!r} and {name!r} are the same cell; give it once")
        cells[cell] = name
    return out


def condition_dir(name: str) -> str:
    """A directory name for a condition (its perturbations, filesystem-safe)."""
    return re.sub(r"[^A-Za-z0-9._=,+-]+", "_", name)


def trials(c: Campaign) -> list[TrialConfig]:
    """Every trial of the campaign, one results file each; each policy gets
    the ``--policy-option`` keys its options have."""
    from policies import policy_class
    from policies.base import option_names

    def options_of(pol: str) -> list[str]:
        keys = option_names(policy_class(pol, "--policies"))
        return [kv for kv in c.policy_option if kv.partition("=")[0] in keys]

    return [TrialConfig(**dict(c.run_options(), perturb=c.perturb + extra, policy_option=options_of(pol)), policy=pol,
                        socket=sock, episodes=c.episodes,
                        out=os.path.join(c.out, condition_dir(name), f"{condition_dir(pol)}_{sock}.jsonl"))
            for name, extra in conditions(c) for sock in c.sockets for pol in c.policies]


def check(c: Campaign) -> tuple[list, list[str]]:
    """Every option and every trial's inputs checked; nothing built or written
    yet. Returns the (trial, prepared inputs) to run, and the trials left out
    because their policy needs the fixed cameras in a condition without them."""
    check_range("--episodes", c.episodes, 1, 100_000)
    check_range("--workers", c.workers, 1, 64)
    check_force_limit(c.force_limit)
    if not c.policies or not c.sockets:
        raise InputError("--policies and --sockets: give at least one of each")
    for opt, xs in (("--policies", c.policies), ("--sockets", c.sockets)):
        dup = sorted({x for x in xs if xs.count(x) > 1})
        if dup:
            raise InputError(f"{opt} {dup[0]}: given more than once")
    if os.path.exists(c.out) and not os.path.isdir(c.out):
        raise InputError(f"--out {c.out!r} is a file; give a directory")
    if c.backend == "ray":
        _import_ray()
        if c.ray_address is not None:
            _probe_ray_head(c.ray_address)
    from policies import policy_class
    from policies.base import parse_options

    parse_options({p: policy_class(p, "--policies") for p in c.policies}, c.policy_option)
    plan, skipped = [], []
    for t in trials(c):
        if policy_class(t.policy, "--policies").needs_approach_cameras and not parse_perturb(t.perturb).approach_cameras:
            skipped.append(f"{t.policy}/{t.socket} [{' '.join(t.perturb)}]: needs the fixed cameras")
            continue
        plan.append((t, prepare(t)))
    if not plan:
        raise InputError("no trial of this campaign can run: " + "; ".join(skipped))
    return plan, skipped


def _import_ray():
    try:
        import ray
    except ImportError:
        raise InputError("--backend ray needs Ray: pip install -e '.[ray]'") from None
    return ray


RAY_PROBE_TIMEOUT_S = 5.0
"""How long the check of --ray-address waits for the head to answer (s)."""
_HTTP2_PREFACE = b"PRI * HTTP/2.0\r\n\r\nSM\r\n\r\n" + bytes([0, 0, 0, 4, 0, 0, 0, 0, 0])
"""An HTTP/2 client's connection preface and an empty SETTINGS frame: a
gRPC server (a Ray head's GCS, Ray Client's server) answers with a SETTINGS
frame of its own."""


def _head_address(address: str) -> str:
    """HOST:PORT of the head ``address`` names (``auto``: the one RAY_ADDRESS
    or the last `ray start` on this machine names), or an InputError."""
    if "://" in address:
        return address.split("://", 1)[1]
    if address != "auto":
        return address
    # Ray's own resolution of 'auto' (RAY_ADDRESS, the last `ray start`'s file, a running head), as ray.init does it.
    from ray._private.services import canonicalize_bootstrap_address

    try:
        found = canonicalize_bootstrap_address("auto")
    except ConnectionError as e:
        raise InputError(f"--ray-address auto: {e}") from None
    if found is None:
        raise InputError("--ray-address auto: no running Ray cluster on this machine (start one with "
                         "`ray start --head`, or leave out --ray-address for a private one)")
    return found


def _probe_ray_head(address: str) -> None:
    """An InputError within about twice RAY_PROBE_TIMEOUT_S unless a gRPC
    server answers at the head ``address`` names: at a dead address, or one
    where something else listens, ray.init would wait for minutes."""
    head = _head_address(address)
    host, _, port = head.rpartition(":")
    try:
        conn = socket.create_connection((host.strip("[]"), int(port)), timeout=RAY_PROBE_TIMEOUT_S)
    except (OSError, ValueError) as e:
        raise InputError(f"--ray-address {address}: no Ray cluster answers at {head} ({e}); start one with "
                         "`ray start --head`, or leave out --ray-address for a private one") from None
    reply = b""
    with conn:
        try:
            conn.sendall(_HTTP2_PREFACE)
            while len(reply) < 9:
                chunk = conn.recv(9 - len(reply))
                if not chunk:
                    break
                reply += chunk
        except OSError:
            pass  # a reset, or no reply in time: no Ray head either, said below
    if len(reply) < 9 or reply[3] != 4:
        raise InputError(f"--ray-address {address}: {head} answers, but not as a Ray cluster's head (no gRPC server)")


@contextlib.contextmanager
def _ray_session(address: str | None):
    """Ray, joined to the cluster at ``address`` (checked by :func:`check`)
    or, with none, to a private local instance started for this campaign and
    stopped with it (never one RAY_ADDRESS or an earlier `ray start` names);
    a cluster that refuses this driver (another token, say) is an InputError."""
    ray = _import_ray()
    try:
        # A joined cluster's workers do not inherit this process's environment:
        # a user's connector types (--connectors) and cameras (--cameras) reach them as the variable
        # naming their directories (the same paths on every node).
        from vfi.cameras import ENV_VAR as CAMERAS_ENV
        from vfi.connectors import ENV_VAR
        from vfi.paths import MODELS_ENV

        env = {"OMP_NUM_THREADS": "1", "LP_NUM_THREADS": "1"}
        for var in (ENV_VAR, MODELS_ENV, CAMERAS_ENV):
            if os.environ.get(var):
                env[var] = os.environ[var]
        ray.init(address=address or "local", include_dashboard=False, log_to_driver=False, runtime_env={"env_vars": env})
    except ConnectionError as e:
        if address is None:
            raise
        raise InputError(f"--ray-address {address}: the cluster refused this driver: {e}") from None
    try:
        yield ray
    finally:
        ray.shutdown()


# ---------------------------------------------------------------- the worker

_ENVS: OrderedDict = OrderedDict()
MAX_ENVS = 3
"""Environments a worker keeps built (least recently used closed first)."""
BLOCK = 10
"""Episodes of one socket type and condition run together."""


def episode_record(trial: int, job: EpisodeJob) -> tuple[int, dict]:
    """Run one episode of a campaign, ``job`` of the trial of index ``trial``;
    returns (``trial``, its record). The worker's environment for the job's
    socket type and cell is built on first use and kept, as is its policy
    host (started first, so that its imports overlap the first build); the
    record depends only on ``job``."""
    from tasks import make_env
    from vfi.eval.cell import policy_host

    policy_host()
    key = (job.socket, repr(job.cell.to_dict()))
    if key not in _ENVS:
        if len(_ENVS) >= MAX_ENVS:
            _ENVS.popitem(last=False)[1].close()
        _ENVS[key] = make_env(job.socket, job.cell)
    _ENVS.move_to_end(key)
    rec, _ = run_episode(_ENVS[key], job)
    return trial, rec


def render_threads(workers: int) -> int:
    """Render threads per worker: the machine's cores shared out, so that N
    workers on N cores each render on one (lavapipe otherwise starts a thread
    per core in every worker, and they contend)."""
    return max(1, (os.cpu_count() or 1) // workers)


def _worker_init(parent: int, threads: int) -> None:
    """A pool process: its share of the render threads (set before the
    renderer loads), and gone when the driver is."""
    os.environ.setdefault("LP_NUM_THREADS", str(threads))

    def watch():
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(0)

    threading.Thread(target=watch, daemon=True).start()


# ---------------------------------------------------------------- the driver

def _units(plan, writers) -> list[tuple[int, EpisodeJob]]:
    """The episodes not yet in any results file: (trial index, job)."""
    units = [(k, episode_job(t, p, i)) for i in range(plan[0][0].episodes)
             for k, (t, p) in enumerate(plan) if i not in writers[k].done]
    # Blocks of BLOCK episodes per environment: a worker mostly reuses the
    # one it has built, and a campaign stopped early has every socket type and
    # condition about equally far along.
    return sorted(units, key=lambda u: (u[1].episode // BLOCK, u[1].socket, repr(u[1].cell.to_dict()), u[1].episode))


def _run_local(units, record, workers: int) -> None:
    if workers == 1:
        for k, job in units:
            record(*episode_record(k, job))
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    todo = {(k, job.episode): (k, job) for k, job in units}
    restarts = 0
    while todo:
        try:
            with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_worker_init,
                                     initargs=(os.getpid(), render_threads(workers))) as pool:
                futs = [pool.submit(episode_record, k, job) for k, job in todo.values()]
                for f in as_completed(futs):
                    k, rec = f.result()
                    record(k, rec)
                    todo.pop((k, rec["episode"]))
        except BrokenProcessPool:
            # A worker died (killed, out of memory): the episodes it and the
            # others had not returned run again in a fresh pool.
            restarts += 1
            if restarts > 3:
                raise RuntimeError(f"campaign workers died {restarts} times; {len(todo)} episodes not run") from None


def _run_ray(ray, units, record, workers: int) -> None:
    remote = ray.remote(num_cpus=1, max_retries=3)(episode_record)
    pending, queue = [], list(units)
    while queue or pending:
        while queue and len(pending) < workers:
            pending.append(remote.remote(*queue.pop(0)))
        ready, pending = ray.wait(pending, num_returns=1)
        record(*ray.get(ready[0]))


def run_campaign(c: Campaign, progress: bool = True) -> dict:
    """Run (or resume) a campaign; returns its summary and paired comparisons."""
    from contextlib import ExitStack

    from tqdm import tqdm

    from vfi.eval.stats import paired_comparisons

    t0 = time.time()
    plan, skipped = check(c)
    for s in skipped:
        print(f"campaign: left out {s}")
    total = len(plan) * c.episodes
    with ExitStack() as stack:
        # Ray first: a cluster that refuses this driver leaves no file behind.
        ray = stack.enter_context(_ray_session(c.ray_address)) if c.backend == "ray" else None
        writers = [stack.enter_context(ResultsWriter(t.out, p.config)) for t, p in plan]
        units = _units(plan, writers)
        seated = {pol: [0, 0] for pol in c.policies}
        for k, w in enumerate(writers):
            for rec in w.done.values():
                seated[plan[k][0].policy][0] += bool(rec["success"])
                seated[plan[k][0].policy][1] += 1
        bar = tqdm(total=total, initial=total - len(units), desc="campaign", disable=not progress, smoothing=0.1)

        def record(k: int, rec: dict) -> None:
            writers[k].append(rec)
            s = seated[plan[k][0].policy]
            s[0] += bool(rec["success"])
            s[1] += 1
            bar.set_postfix_str(" ".join(f"{pol} {a}/{n}" for pol, (a, n) in seated.items()), refresh=False)
            bar.update(1)

        if ray is not None:
            _run_ray(ray, units, record, c.workers)
        else:
            _run_local(units, record, c.workers)
        bar.close()
    wall = time.time() - t0
    recs = [r for t, _ in plan for r in read_records(t.out)]
    return dict(summary=summarize(recs), paired=paired_comparisons(recs), files=[t.out for t, _ in plan], skipped=skipped,
                ran=len(units), wall_s=round(wall, 1), episodes_per_hour=round(3600 * len(units) / wall, 1) if units else None)


def run_campaign_cmd(c: Campaign) -> dict:
    res = run_campaign(c)
    print(summary_table(res["summary"]))
    return dict(command="campaign", out=c.out, episodes=len(res["files"]) * c.episodes, **res)
