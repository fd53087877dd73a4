"""The ``vfi`` command: parsing and dispatch only.

Each subcommand is a typed dataclass (parsed by tyro) with its runner beside
it, in the module that does the work; every runner returns the headline
figures, printed as one JSON object on the last line. Bad input is a
:class:`vfi.errors.InputError` raised before anything is built or written,
printed as ``vfi: error: ...`` with exit status 2; any other exception is a
bug or a failure of the run and propagates as a traceback (exit status 1).

``--connectors DIR``, anywhere on any command's line, adds the connector
types of ``DIR/*.toml`` (docs/connectors.md) to the shipped ones: it is
appended to ``VFI_CONNECTORS``, which the processes the command starts (the
campaign's workers) inherit; the policy host is sent its spec.
``--models DIR`` does the same for model files (``VFI_MODELS``): a file in
DIR stands in for the shipped ``checkpoints/`` file of the same name
(docs/new_connector.md).
``--cameras DIR`` (or a shipped set's name: default, paper, ccir) chooses the
fixed cameras (``DIR/mono1.toml``, ``DIR/mono2.toml``; docs/cell.md) for the
command and the processes it starts (``VFI_CAMERAS``).
"""

from __future__ import annotations

import dataclasses
import importlib
import json
import os
import sys

import tyro

from vfi.errors import InputError
from vfi.provenance import set_command

COMMANDS: dict[tuple[str, ...], tuple[str, str, str]] = {
    ("demo",): ("vfi.eval.demo", "Demo", "run_demo"),
    ("trial",): ("vfi.eval.trial", "TrialConfig", "run_trial_cmd"),
    ("campaign",): ("vfi.eval.campaign", "Campaign", "run_campaign_cmd"),
    ("report",): ("vfi.eval.report", "Report", "run_report"),
    ("bench",): ("vfi.eval.bench", "Bench", "run_bench"),
    ("calibrate", "ft"): ("vfi.eval.calibrate", "CalibrateFt", "run_calibrate_ft"),
    ("calibrate", "intrinsics"): ("vfi.eval.calibrate", "CalibrateIntrinsics", "run_calibrate_intrinsics"),
    ("calibrate", "hand-eye"): ("vfi.eval.calibrate", "CalibrateHandEye", "run_calibrate_hand_eye"),
    ("calibrate", "stereo"): ("vfi.eval.calibrate", "CalibrateStereo", "run_calibrate_stereo"),
    ("eval", "pose"): ("vfi.eval.pose", "EvalPose", "run_eval_pose"),
    ("eval", "approach"): ("vfi.eval.approach", "EvalApproach", "run_eval_approach"),
    ("eval", "detector"): ("vfi.eval.detector", "EvalDetector", "run_eval_detector"),
    ("dataset", "detector"): ("vfi.eval.detector", "DatasetDetector", "run_dataset_detector"),
    ("train", "detector"): ("vfi.eval.detector", "TrainDetector", "run_train_detector"),
    ("train", "superres"): ("vfi.eval.superres", "TrainSuperres", "run_train_superres"),
    ("collect", "force"): ("vfi.eval.force", "CollectForce", "run_collect_force"),
    ("train", "force"): ("vfi.eval.force", "TrainForce", "run_train_force"),
    ("eval", "force"): ("vfi.eval.force", "EvalForce", "run_eval_force"),
}
"""Command words -> (module, config dataclass, runner)."""


GLOBAL_OPTIONS = ("\n\nOn every command, anywhere on its line: --connectors DIR adds the connector types of "
                  "DIR/*.toml; --models DIR reads model files of the shipped names from DIR first "
                  "(docs/new_connector.md); --cameras DIR chooses the fixed cameras (DIR/mono1.toml and "
                  "mono2.toml, or a shipped set: default, paper, ccir; docs/cell.md).")
"""What every command's ``--help`` says of the options :func:`main` takes before tyro."""


def resolve(key: tuple[str, ...]):
    """(config class, runner, defaults loader or None) of a command: a module
    with ``load_defaults(path)`` takes its options from a file named by
    ``--config``, the command line overriding it."""
    mod, cls, run = COMMANDS[key]
    m = importlib.import_module(mod)
    return getattr(m, cls), getattr(m, run), getattr(m, "load_defaults", None)


def _config_file(args: list[str]) -> str | None:
    for i, a in enumerate(args):
        if a == "--config" and i + 1 < len(args):
            return args[i + 1]
        if a.startswith("--config="):
            return a.split("=", 1)[1]
    return None


def _dir_options(argv: list[str], option: str, what: str) -> tuple[list[str], list[str]]:
    """(``argv`` without its ``option DIR`` options, the DIRs)."""
    rest, dirs, it = [], [], iter(argv)
    for a in it:
        if a == option:
            d = next(it, None)
            if d is None:
                raise InputError(f"{option}: give a directory of {what}")
            dirs.append(d)
        elif a.startswith(option + "="):
            dirs.append(a.split("=", 1)[1])
        else:
            rest.append(a)
    return rest, dirs


def _append_env(var: str, d: str) -> None:
    old = os.environ.get(var)
    os.environ[var] = os.pathsep.join(filter(None, (old, os.path.abspath(os.path.expanduser(d)))))


def _use_connectors(dirs: list[str]) -> None:
    """Load the types of ``VFI_CONNECTORS`` and ``dirs`` here, and name
    ``dirs`` in ``VFI_CONNECTORS`` for the processes this one starts."""
    from vfi import connectors  # importing it loads VFI_CONNECTORS

    for d in dirs:
        connectors.add_connectors(d)
        _append_env(connectors.ENV_VAR, d)


def _use_models(dirs: list[str]) -> None:
    """Name ``dirs`` in ``VFI_MODELS``, each checked to be a directory."""
    from vfi.paths import MODELS_ENV

    for d in dirs:
        if not os.path.isdir(os.path.expanduser(d)):
            raise InputError(f"--models {d}: no such directory (give a directory of model files)")
        _append_env(MODELS_ENV, d)


def _use_cameras(dirs: list[str]) -> None:
    """Check the camera set ``dirs`` names (one at most) and name it in
    ``VFI_CAMERAS`` for this process and those it starts."""
    from vfi import cameras

    if len(dirs) > 1:
        raise InputError(f"--cameras given {len(dirs)} times: a cell has one set of fixed cameras")
    if dirs:
        s = cameras.load_camera_set(dirs[0])
        os.environ[cameras.ENV_VAR] = s.name if s.directory == str(cameras.SPEC_DIR / s.name) else s.directory


def main(argv: list[str] | None = None) -> None:
    argv = sys.argv[1:] if argv is None else argv
    command = argv
    try:
        argv, dirs = _dir_options(argv, "--connectors", "connector spec files (*.toml)")
        _use_connectors(dirs)
        argv, dirs = _dir_options(argv, "--models", "model files")
        _use_models(dirs)
        argv, dirs = _dir_options(argv, "--cameras", "camera files (mono1.toml, mono2.toml)")
        _use_cameras(dirs)
    except InputError as e:
        print(f"vfi: error: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    for key in sorted(COMMANDS, key=lambda k: -len(k)):
        if tuple(argv[: len(key)]) == key:
            cls, runner, load_defaults = resolve(key)
            assert dataclasses.is_dataclass(cls), f"{cls.__name__} is not a config dataclass"
            args = argv[len(key):]
            set_command(command)
            try:
                path = _config_file(args) if load_defaults else None
                default = load_defaults(path) if path else None
                cfg = tyro.cli(cls, args=args, prog="vfi " + " ".join(key), default=default,
                               description=(cls.__doc__ or "").strip() + GLOBAL_OPTIONS)
                if getattr(cfg, "seed", 0) < 0:
                    raise InputError(f"--seed {cfg.seed}: must be >= 0")
                res = runner(cfg)
            except InputError as e:
                print(f"vfi: error: {e}", file=sys.stderr)
                raise SystemExit(2) from None
            print(json.dumps(res))
            return
    names = ", ".join(" ".join(k) for k in COMMANDS)
    print(f"vfi: unknown command {' '.join(argv[:2])!r}; commands: {names}", file=sys.stderr)
    raise SystemExit(2)


if __name__ == "__main__":
    main()
