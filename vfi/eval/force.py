"""`vfi collect force`, `vfi train force`, `vfi eval force`: the force stage's
vision-labelled presses, its network, and the network on held-out presses.

Collection (the two-camera paper: the network's samples are labelled by the
vision system, the robot alone being too inaccurate): in each episode the plug
is taught into the target port once (the truth-scripted insertion stands in
for an integrator jogging the robot, as in `vfi calibrate stereo`) and lifted
straight out; the two fixed cameras measure the plug's offset over the opening
at that hover; then the robot presses (``vfi.control.probe.press_probe``) at
random lateral offsets and yaws about the taught socket. Each press's label is
the look's offset plus the displacement the arm made since, its yaw the
commanded rotation from the seat; the truth is stored beside it.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field

import numpy as np

from vfi.config import check_range
from vfi.connectors import get_spec
from vfi.control.probe import check_design
from vfi.errors import InputError
from vfi.force.dataset import SCHEMA, VERSION
from vfi.paths import APPROACH_DZ, DEFAULT_CALIB_DIR, DEFAULT_FORCE_LIMIT, STEREO_FILE, calib_path
from vfi.provenance import ROOT, code_version, command_line, parse_calib_dir, without_hardware_seed
from vfi.results import ResultsWriter, check_output_path, finite, write_records
from vfi.seeds import TRAIN, check_evaluation_seeds, check_training_seeds

YAW_SEATS_DEG = 0.65
"""Largest yaw about the socket axis at which a plug still seats (measured for
HDMI in this cell: 0.5 and 1.0 deg seat at the true position, 1.5 jams; at the
jam |yaw| below ~0.65 deg went in). The network's target zone with the capture range."""


@dataclass
class CollectForce:
    """Vision-labelled probing presses (see the module docstring)."""

    socket: str = "hdmi"
    """Plug/socket type."""
    episodes: int = 20
    """Episodes (seeds seed, seed + 1, ...), one taught seat each."""
    presses: int = 30
    """Presses per episode."""
    max_offset_mm: float = 1.5
    """Lateral offsets uniform in +-this per axis about the taught socket (mm, at most 3)."""
    max_yaw_deg: float = 2.5
    """Yaws uniform in +-this about the socket axis (degrees, at most 5)."""
    near_frac: float = 0.0
    """Share of the presses whose lateral offset is drawn in +-near_mm instead
    (where the plug overlaps the opening and a yaw jam tells its yaw)."""
    near_mm: float = 0.5
    """Half-width of the near draws (mm)."""
    force_limit: float = DEFAULT_FORCE_LIMIT
    """Wrench bound of every motion (N)."""
    seed: int = TRAIN.start
    """First episode seed (training seeds for a training set; development or
    test seeds for held-out presses)."""
    calib_dir: str = DEFAULT_CALIB_DIR
    """stereo.json for the look that labels the presses."""
    perturb: list[str] = field(default_factory=list)
    """Cell settings as KEY=VALUE."""
    out: str = "out/force/hdmi_train.jsonl"
    """Dataset file (JSON lines, appended; a re-run resumes)."""
    probe: str = "straight"
    """Probe design (``vfi.control.probe.PROBE_DESIGNS``): ``straight`` (one
    press), ``tilted`` or ``corner`` (the straight press, then four
    tilted-edge presses), ``all`` (every press of both, to compare the designs
    on the same presses), ``slide`` (the straight press, then four
    press-and-slides: each axis both ways; it serves ``slide+``, each axis
    toward + only)."""


def _truth_offset(env) -> list[float]:
    """The plug's true offset from the target opening: x, y (mm), yaw (deg)."""
    from vfi.geometry import inv

    X = inv(env.target_socket_pose) @ env.plug_pose()
    return [X[0, 3] * 1e3, X[1, 3] * 1e3, float(np.degrees(np.arctan2(X[1, 0], X[0, 0])))]


def collect_episode(env, seed: int, presses: int, cams, G, zero, max_offset: float, max_yaw: float,
                    force_limit: float, near_frac: float = 0.0, near: float = 0.0,
                    probe: str = "straight") -> tuple[list[dict], str | None]:
    """One episode's presses, or ([], why) when the teach or the look fails."""
    from tasks.interface import CellArm
    from tasks.scripted import scripted_insert
    from vfi.control.motion import move_linear, pre_insertion_pose
    from vfi.control.probe import PROBE_HOVER_DZ, probe_pose, run_probe
    from vfi.geometry import make_pose
    from vfi.perception.approach_measure import approach_estimate
    from vfi.perception.approach_model import fixed_views, socket_frame_error

    env.reset(seed=seed)
    spec = env.connector
    taught = scripted_insert(env)
    if not taught.success:
        return [], f"teach: {taught.reason}"
    arm = CellArm(env)
    X_Ws = arm.tool_pose() @ make_pose(p=np.array([0.0, 0.0, spec.insertion_depth]))
    move_linear(arm, pre_insertion_pose(X_Ws, spec.insertion_depth + APPROACH_DZ), speed=0.01)
    move_linear(arm, pre_insertion_pose(X_Ws, APPROACH_DZ), speed=0.01)
    views = [fixed_views(arm.observe(("mono1", "mono2")).cameras, cams) for _ in range(3)]
    est = approach_estimate([v[0] for v in views], views[0][1], arm.tool_pose(), X_Ws, spec, G, zero)
    if est.failure is not None:
        return [], f"look: {est.failure}"
    E_s = socket_frame_error(est.E_W, X_Ws)
    rng = np.random.default_rng([seed, 11])
    out = []
    for k in range(presses):
        half = near if rng.random() < near_frac else max_offset
        dx, dy = rng.uniform(-half, half, 2)
        yaw = rng.uniform(-max_yaw, max_yaw)
        move_linear(arm, probe_pose(X_Ws, dx, dy, yaw, PROBE_HOVER_DZ), speed=0.05)
        truth = _truth_offset(env)
        t0 = arm.t
        ps = run_probe(arm, X_Ws, dx, dy, yaw, spec.insertion_depth, force_limit, probe)
        rd = ps.straight
        stalled = not rd.went_in and ps.failure is None
        out.append(dict(key=f"{seed}/{k}", episode=seed, k=k, features=ps.features().tolist() if stalled else None,
                        seated=rd.went_in, failure=ps.failure, depth_mm=rd.depth * 1e3,
                        tilted_depth_mm=[r.depth * 1e3 for r in ps.steps], probe_s=arm.t - t0,
                        press_s=[r.t for r in [rd, *ps.steps]],
                        commanded=[dx * 1e3, dy * 1e3, float(np.degrees(yaw))],
                        label_vision=[(E_s[0] + dx) * 1e3, (E_s[1] + dy) * 1e3, float(np.degrees(yaw))],
                        label_truth=truth, look_E_s_mm=[float(v) * 1e3 for v in E_s], q=arm.observe().q.tolist()))
        if rd.went_in:
            move_linear(arm, probe_pose(X_Ws, dx, dy, yaw, PROBE_HOVER_DZ), speed=0.02)
    return out, None


def run_collect_force(a: CollectForce) -> dict:
    from tqdm import tqdm

    from tasks import make_env
    from vfi.cell_calibration import CellCalibration
    from vfi.config import parse_perturb
    from vfi.eval.trial import check_force_limit
    from vfi.perception.approach_model import nominal_mono_cameras

    spec = get_spec(a.socket)
    for name, v, lo, hi in (("--episodes", a.episodes, 1, 10_000), ("--presses", a.presses, 1, 1000),
                            ("--max-offset-mm", a.max_offset_mm, 0, 3.0), ("--max-yaw-deg", a.max_yaw_deg, 0, 5.0),
                            ("--near-frac", a.near_frac, 0, 1.0), ("--near-mm", a.near_mm, 0, 3.0)):
        check_range(name, v, lo, hi)
    check_force_limit(a.force_limit)
    check_design(a.probe)
    if a.seed >= TRAIN.stop:
        split = check_evaluation_seeds(a.seed, a.episodes)
    else:
        check_training_seeds(a.seed, a.episodes)
        split = "train"
    cell = parse_perturb(a.perturb)
    if not cell.approach_cameras:
        raise InputError("collect force labels presses with the fixed cameras; this cell has none (approach_cameras=False)")
    calib_dir = calib_path(parse_calib_dir(a.calib_dir))
    if calib_dir is None:
        raise InputError("--calib-dir none: the labelling look needs the taught stereo.json")
    cal = CellCalibration.read(calib_dir, (STEREO_FILE,), cell.hardware())
    check_output_path(a.out)
    config = dict(schema=SCHEMA, version=VERSION, socket=a.socket, cell=cell.to_dict(), calibration=cal.files,
                  max_offset_mm=a.max_offset_mm, max_yaw_deg=a.max_yaw_deg, near_frac=a.near_frac, near_mm=a.near_mm,
                  presses=a.presses, force_limit=a.force_limit,
                  seeds=dict(first=a.seed, episodes=a.episodes, split=split), probe=a.probe,
                  code_version=code_version(), command=command_line())
    t0, n_new, skipped = time.time(), 0, []
    with ResultsWriter(a.out, config, key="key") as w:
        done_eps = {r["episode"] for r in w.done.values()}
        todo = [s for s in range(a.seed, a.seed + a.episodes) if s not in done_eps]
        env = make_env(a.socket, cell) if todo else None
        cams = nominal_mono_cameras(cell.panel_xyz)
        for seed in tqdm(todo, desc=f"collect force {a.socket}"):
            recs, why = collect_episode(env, seed, a.presses, cams, cal.stereo.G, cal.stereo.zero(a.socket),
                                        a.max_offset_mm * 1e-3,
                                        np.radians(a.max_yaw_deg), a.force_limit, a.near_frac, a.near_mm * 1e-3,
                                        a.probe)
            if why:
                skipped.append(f"episode {seed}: {why}")
            for r in recs:
                w.append(r)
            n_new += len(recs)
        if env is not None:
            env.close()
        recs = list(w.done.values())
    wall = time.time() - t0
    stalled = [r for r in recs if not r["seated"] and r["failure"] is None]
    lab = np.array([r["label_vision"] for r in stalled]) - np.array([r["label_truth"] for r in stalled]) if stalled else None
    return dict(command="collect force", out=a.out, socket=spec.name, samples=len(recs), stalled=len(stalled),
                seated=sum(r["seated"] for r in recs), failed=sum(r["failure"] is not None for r in recs),
                skipped_episodes=skipped, new_samples=n_new,
                samples_per_min=round(60 * n_new / wall, 1) if n_new else None,
                vision_label_err_mm_rms=None if lab is None else [round(float(v), 3) for v in np.sqrt((lab[:, :2] ** 2).mean(0))])


@dataclass
class TrainForce:
    """Train the force network on one or more `vfi collect force` files
    (whole episodes held out for validation; early stopping) and fit the
    linear and k-nearest-neighbour baselines on the same split."""

    data: list[str] = field(default_factory=lambda: ["out/force/hdmi_train.jsonl"])
    """Dataset files (training seeds)."""
    labels: str = "vision"
    """Label source: 'vision' (the cameras' look; the paper's) or 'truth' (the ablation)."""
    out: str = "checkpoints/force_hdmi.pt"
    """Checkpoint to write."""
    seed: int = 0
    """Initialisation, shuffling and split seed."""
    val_frac: float = 0.2
    """Share of the episodes held out for validation and early stopping."""
    hidden: int = 32
    """Units per hidden layer."""
    probe: str | None = None
    """Probe design whose features to train on (default: the files' own; a
    file collected with ``all`` serves every design)."""
    max_episodes: int = 0
    """Train on the presses of the first this many episodes only (a learning
    curve's points); 0 takes them all."""
    overwrite: bool = False
    """Allow writing over a checkpoint shipped in the repository's checkpoints/."""


def _check_splits(d, allowed: tuple[str, ...], what: str) -> None:
    for path, split in d.splits.items():
        if split not in allowed:
            raise InputError(f"{path}: collected on {'training' if split == 'train' else split} seeds; {what}")


def run_train_force(a: TrainForce) -> dict:
    import torch

    from vfi.force.dataset import load_force_data, split_by_episode, subset_episodes
    from vfi.force.network import TrainConfig, fit_baselines, save_force_net, train_force_net
    from vfi.provenance import sha256

    if not 0 < a.val_frac < 1:
        raise InputError(f"--val-frac {a.val_frac}: must be within (0, 1)")
    check_range("--hidden", a.hidden, 4, 512)
    if a.probe is not None:
        check_design(a.probe)
    shipped = os.path.join(ROOT, "checkpoints")
    if not a.overwrite and os.path.exists(a.out) and os.path.realpath(a.out).startswith(os.path.realpath(shipped) + os.sep):
        raise InputError(f"--out {a.out}: a shipped checkpoint; write elsewhere or pass --overwrite")
    check_output_path(a.out)
    torch.set_num_threads(1)
    check_range("--max-episodes", a.max_episodes, 0, 100_000)
    d = load_force_data(a.data, a.labels, a.probe)
    _check_splits(d, ("train",), "train on training seeds only")
    if a.max_episodes:
        d = subset_episodes(d, a.max_episodes)
    tr, va = split_by_episode(d.episode, a.val_frac, a.seed)
    net, log = train_force_net(d.X, d.Y, tr, va, a.seed, TrainConfig(hidden=a.hidden))
    meta = dict(labels=a.labels, socket=d.meta["socket"], probe=d.probe,
                dataset_sha256={os.path.basename(p): sha256(p) for p in a.data},
                collection=without_hardware_seed(d.meta), max_episodes=a.max_episodes, n_train=int(tr.sum()),
                n_val=int(va.sum()), seed=a.seed,
                hidden=a.hidden,
                code_version=code_version(), command=command_line(), epochs=log["epochs"], train_s=round(log["train_s"], 2))
    save_force_net(net, a.out, meta)
    curve_path = os.path.splitext(a.out)[0] + "_curve.png"
    _plot_curve(log["curve"], curve_path)
    base = fit_baselines(d.X, d.Y, tr)
    from vfi.force.network import predict

    val = {"network": predict(net, d.X[va])} | {k: m.predict(d.X[va]) for k, m in base.items()}
    spec = get_spec(d.meta["socket"])
    return dict(command="train force", out=a.out, labels=a.labels, n_train=int(tr.sum()), n_val=int(va.sum()),
                epochs=log["epochs"], train_s=round(log["train_s"], 2), curve=curve_path,
                val_vs_truth={k: correction_figures(d.Y_truth[va], p, spec.capture_range) for k, p in val.items()})


def _plot_curve(curve: list, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    c = np.array(curve)
    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.semilogy(c[:, 0], c[:, 1], label="train")
    ax.semilogy(c[:, 0], c[:, 2], label="validation")
    ax.set_xlabel("epoch")
    ax.set_ylabel("weighted MSE (scaled units)")
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def correction_figures(Y_truth: np.ndarray, corr: np.ndarray, capture_range) -> dict:
    """Where one correction leaves the plug (truth offset + correction):
    share inside the capture range, inside it with a yaw that seats, median
    lateral and yaw residuals; and the same for no correction."""
    def figs(res):
        lat = (np.abs(res[:, 0]) < capture_range[0] * 1e3) & (np.abs(res[:, 1]) < capture_range[1] * 1e3)
        ok = lat & (np.abs(res[:, 2]) < YAW_SEATS_DEG)
        r = np.hypot(res[:, 0], res[:, 1])
        return dict(in_capture=round(float(lat.mean()), 4), in_capture_and_yaw=round(float(ok.mean()), 4),
                    lateral_median_mm=round(float(np.median(r)), 3), lateral_p95_mm=round(float(np.percentile(r, 95)), 3),
                    yaw_median_deg=round(float(np.median(np.abs(res[:, 2]))), 3),
                    yaw_p95_deg=round(float(np.percentile(np.abs(res[:, 2]), 95)), 3))

    return dict(n=len(Y_truth), after=figs(Y_truth + corr), before=figs(Y_truth))


@dataclass
class EvalForce:
    """The force network on held-out presses (a `vfi collect force` file on
    development or test seeds): one correction's residual against the truth,
    beside the linear and kNN baselines fitted on the network's training data."""

    checkpoint: str = "checkpoints/force_hdmi.pt"
    """Force-network checkpoint."""
    data: list[str] = field(default_factory=list)
    """Held-out dataset files (not training seeds); none: the sequences only."""
    train_data: list[str] = field(default_factory=list)
    """The network's training files, to fit the baselines on (default: none, no baselines)."""
    trials: int = 0
    """Also run this many probing sequences in the cell (episode seeds seed,
    seed + 1, ...: a taught seat, a start uniform in +-max_offset_mm and
    +-max_yaw_deg, up to max_corrections presses fused into one belief, as
    the force policies probe) and report the fused residual and the
    belief's coverage after each; 0 skips it."""
    max_corrections: int = 4
    """Presses per sequence."""
    max_offset_mm: float = 1.5
    """Start offsets of the sequences, uniform per axis (mm)."""
    max_yaw_deg: float = 3.0
    """Start yaws of the sequences (degrees)."""
    seed: int = 5_000
    """First episode seed of the sequences (development or test seeds)."""
    out: str = "out/force_eval"
    """Output directory (eval.json, per-press residuals, sequences.jsonl)."""


def run_eval_force(a: EvalForce) -> dict:
    import json

    import torch

    from vfi.force.network import checkpoint_probe, load_force_net

    check_range("--trials", a.trials, 0, 10_000)
    check_range("--max-corrections", a.max_corrections, 1, 10)
    if not a.data and not a.trials:
        raise InputError("--data: give held-out presses, or --trials N for the sequences in the cell, or both")
    if a.trials:
        check_evaluation_seeds(a.seed, a.trials)
    check_output_path(os.path.join(a.out, "eval.json"))
    torch.set_num_threads(1)
    net, meta = load_force_net(a.checkpoint)
    probe = checkpoint_probe(meta)
    spec = get_spec(meta["socket"])
    res = dict(command="eval force", checkpoint=a.checkpoint, labels=meta["labels"], probe=probe)
    rows = None
    if a.data:
        fields, rows = _held_out(a, net, meta, probe, spec)
        res.update(fields)
    if a.trials:
        res["sequences"] = _run_sequences(a, net, probe, spec)
    os.makedirs(a.out, exist_ok=True)
    if rows is not None:
        write_records(os.path.join(a.out, "residuals.jsonl"), rows)
    with open(os.path.join(a.out, "eval.json"), "w") as f:
        json.dump(finite(res), f, indent=1, allow_nan=False)
    return res


def _held_out(a: EvalForce, net, meta: dict, probe: str, spec) -> tuple[dict, list[dict]]:
    """One correction of the network (and the baselines, given their
    training data) on the held-out presses of ``a.data``: the figures for
    eval.json and a residual row per press."""
    from vfi.force.dataset import load_force_data
    from vfi.force.network import fit_baselines, predict

    d = load_force_data(a.data, meta["labels"], probe)
    _check_splits(d, ("development", "test"), "evaluate on development or test presses")
    if d.meta["socket"] != meta["socket"]:
        raise InputError(f"{a.data[0]} holds {d.meta['socket']} presses; the network is for {meta['socket']}")
    t = time.perf_counter()
    corr = {"network": predict(net, d.X)}
    per_ms = (time.perf_counter() - t) * 1e3 / len(d.X)
    one = d.X[:1]
    t = time.perf_counter()
    for _ in range(200):
        predict(net, one)
    single_ms = (time.perf_counter() - t) * 1e3 / 200
    if a.train_data:
        tr = load_force_data(a.train_data, meta["labels"], probe)
        corr |= {k: m.predict(d.X) for k, m in fit_baselines(tr.X, tr.Y, np.ones(len(tr.X), bool)).items()}
    fields = dict(split=d.meta["seeds"]["split"], n=len(d.X), probe_sim_s_median=d.probe_s_median,
                  inference_ms_per_correction=round(single_ms, 3), batch_ms_per_press=round(per_ms, 4),
                  figures={k: correction_figures(d.Y_truth, c, spec.capture_range) for k, c in corr.items()})
    rows = [dict(truth=list(map(float, y)), **{k: list(map(float, y + c[i])) for k, c in corr.items()})
            for i, y in enumerate(d.Y_truth)]
    return fields, rows


def _run_sequences(a: EvalForce, net, probe: str, spec) -> dict:
    """The force stage's probing (``policies.force.probe``, the policy's own
    loop) in the cell from random starts about a taught seat: the belief's
    prior is the start distribution (uniform in +-max_offset_mm,
    +-max_yaw_deg), each press and its network's correction fused into it.
    After k = 0 ... max_corrections presses: where the belief's best target
    lies against the truth (the fused residual), whether its 95 % region
    holds the truth (coverage), whether a press went in or the belief was
    sure (it stops probing then)."""
    from tqdm import tqdm

    from policies.force import ForceStage, force_checkpoint, offset_pose
    from policies.force import probe as run_probing
    from policies.noise import noise_model
    from tasks import make_env
    from tasks.interface import CellArm
    from tasks.scripted import scripted_insert
    from vfi.belief import GridBelief
    from vfi.control.motion import move_linear
    from vfi.control.probe import PROBE_HOVER_DZ, probe_pose
    from vfi.force.network import load_force_net
    from vfi.geometry import make_pose

    straight, face_net = (net, None) if probe == "straight" else (load_force_net(force_checkpoint(spec.name))[0], net)
    stage = ForceStage(spec, straight, face_net, probe, noise_model(spec.name), 1)
    lim = np.array([a.max_offset_mm * 1e-3, a.max_offset_mm * 1e-3, np.radians(a.max_yaw_deg)])
    env = make_env(spec.name)
    seqs = []
    for seed in tqdm(range(a.seed, a.seed + a.trials), desc="sequences"):
        env.reset(seed=seed)
        if not scripted_insert(env).success:
            continue
        arm = CellArm(env)
        X_Ws = arm.tool_pose() @ make_pose(p=np.array([0.0, 0.0, spec.insertion_depth]))
        move_linear(arm, probe_pose(X_Ws, 0, 0, 0, spec.insertion_depth + PROBE_HOVER_DZ), speed=0.01)
        rng = np.random.default_rng([seed, 12])
        off = rng.uniform(-lim, lim)
        # The estimate the probing starts from is the seat moved by the start
        # offset; the truth is the offset that takes it back.
        X_W0 = offset_pose(X_Ws, off)
        D = np.linalg.inv(X_W0) @ X_Ws
        truth = np.array([D[0, 3], D[1, 3], np.arctan2(D[1, 0], D[0, 0])])
        b = GridBelief.uniform(lim)
        move_linear(arm, probe_pose(X_W0, 0, 0, 0, PROBE_HOVER_DZ), speed=0.05)
        rec = dict(readings=[], belief=[], force_steps=[])
        steps, done = [], None
        for k in range(a.max_corrections + 1):
            g, pc = b.best_target(stage.half)
            steps.append(dict(residual=[float((g[0] - truth[0]) * 1e3), float((g[1] - truth[1]) * 1e3),
                                        float(np.degrees(g[2] - truth[2]))],
                              covered=b.covers(truth), p_capture=round(pc, 4), done=done))
            if done is not None or k == a.max_corrections:
                continue
            pr = run_probing(arm, X_W0, b, stage, DEFAULT_FORCE_LIMIT, rec)
            if pr.went_in is not None:
                done = "went_in"
            elif pr.failure is not None:
                done = pr.failure
            elif pr.presses == 0:
                done = "sure"
        seqs.append(dict(seed=seed, truth=[float(truth[0] * 1e3), float(truth[1] * 1e3), float(np.degrees(truth[2]))],
                         steps=steps, readings=rec["readings"]))
    env.close()
    write_records(os.path.join(a.out, "sequences.jsonl"), seqs)
    out = dict(n=len(seqs))
    for k in range(a.max_corrections + 1):
        st = [s["steps"][k] for s in seqs]
        if not st:
            continue
        lat = np.array([np.hypot(*x["residual"][:2]) for x in st])
        yaw = np.abs([x["residual"][2] for x in st])
        out[f"after_{k}"] = dict(lateral_median_mm=round(float(np.median(lat)), 3),
                                 lateral_p95_mm=round(float(np.percentile(lat, 95)), 3),
                                 yaw_p95_deg=round(float(np.percentile(yaw, 95)), 3),
                                 coverage=round(float(np.mean([x["covered"] for x in st])), 4),
                                 went_in=round(float(np.mean([x["done"] == "went_in" for x in st])), 4))
    return out
