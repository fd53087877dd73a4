"""Connector specs as data files: the shipped files give the drawings'
specs exactly, a bad file is refused with its field named, and a user's
own type (a scratch directory, ``--connectors``) runs a trial."""

import copy
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from vfi import connectors as C
from vfi import protocol as P
from vfi.cell_calibration import CellCalibration
from vfi.connectors import Box2, ConnectorSpec, get_spec, load_spec_file, spec_data, spec_from_data
from vfi.errors import InputError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# What the Python functions of vfi/connectors.py gave before the specs became
# files (their values printed with repr), the HDMI bevels to the last bit.
EXPECTED = {
    "rj45": ConnectorSpec(
        name="rj45", source="FCC 47 CFR 68.500 subpart F, 8-position miniature jack/plug (inch dimensions x 25.4)",
        opening=(Box2(0.0, 0.0, 11.94, 6.99), Box2(0.0, 4.295, 6.35, 1.6)), fills=(),
        plug=(Box2(0.0, 0.0, 11.68, 6.73), Box2(0.0, 4.065, 6.1, 1.4, z0=2.0)),
        insertion_depth_mm=12.0, chamfer_mm=0.4, seat_tolerance_mm=0.3, plug_mass_kg=0.015, overmold_mm=(14.0, 10.0, 14.0),
        shell_rgba=(0.1, 0.1, 0.11, 1.0), interior_rgba=(0.02, 0.02, 0.02, 1.0), plug_rgba=(0.85, 0.88, 0.92, 1.0),
        cell_mm=(18.0, 16.0)),
    "hdmi": ConnectorSpec(
        name="hdmi", source="HDMI Specification 1.4a, Type A receptacle/plug outline (14.00 x 4.55 / 13.90 x 4.45 mm)",
        opening=(Box2(0.0, 0.0, 14.0, 4.55),),
        fills=(Box2(-7.0, -2.275, 2.5021529547664945, 2.5021529547664945, 45.0),
               Box2(7.0, -2.275, 2.5021529547664945, 2.5021529547664945, 45.0)),
        plug=(Box2(0.0, 0.87, 13.9, 2.71), Box2(0.0, 0.0, 10.42, 4.45),
              Box2(-5.21, -0.4850000000000001, 2.4607315985291853, 2.4607315985291853, 45.0),
              Box2(5.21, -0.4850000000000001, 2.4607315985291853, 2.4607315985291853, 45.0)),
        insertion_depth_mm=9.0, chamfer_mm=0.3, seat_tolerance_mm=0.3, plug_mass_kg=0.02, overmold_mm=(20.0, 8.0, 16.0),
        shell_rgba=(0.78, 0.78, 0.8, 1.0), interior_rgba=(0.04, 0.04, 0.05, 1.0), plug_rgba=(0.75, 0.75, 0.78, 1.0),
        cell_mm=(22.0, 12.0)),
    "usb-a": ConnectorSpec(
        name="usb-a", source="USB 2.0 Specification rev. 2.0, section 6.5.3, Series A receptacle/plug",
        opening=(Box2(0.0, 0.0, 12.5, 5.12),), fills=(Box2(0.0, 0.77, 11.0, 1.84, z0=1.0),),
        plug=(Box2(0.0, -1.375, 12.0, 1.75), Box2(0.0, 2.125, 12.0, 0.25), Box2(-5.825, 0.75, 0.35, 2.5),
              Box2(5.825, 0.75, 0.35, 2.5)),
        insertion_depth_mm=11.0, chamfer_mm=0.3, seat_tolerance_mm=0.3, plug_mass_kg=0.012, overmold_mm=(16.0, 8.0, 18.0),
        shell_rgba=(0.8, 0.8, 0.82, 1.0), interior_rgba=(0.05, 0.05, 0.06, 1.0), plug_rgba=(0.78, 0.78, 0.8, 1.0),
        cell_mm=(20.0, 12.0)),
}

MINI = {
    "name": "mini", "source": "made up for the tests: 10 x 4 mm opening, 0.05 mm per side",
    "opening": [{"cx": 0.0, "cy": 0.0, "w": 10.0, "h": 4.0}], "fills": [],
    "plug": [{"cx": 0.0, "cy": 0.0, "w": 9.9, "h": 3.9}],
    "insertion_depth_mm": 8.0, "chamfer_mm": 0.3, "seat_tolerance_mm": 0.3, "plug_mass_kg": 0.01,
    "overmold_mm": [14.0, 7.0, 14.0], "shell_rgba": [0.3, 0.5, 0.7, 1.0], "interior_rgba": [0.03, 0.03, 0.03, 1.0],
    "plug_rgba": [0.7, 0.7, 0.72, 1.0], "cell_mm": [16.0, 10.0],
}
"""A small made-up type: a plain 10 x 4 mm opening, 8 mm deep."""


def _toml(d: dict) -> str:
    """``d`` (the spec schema) as TOML text."""
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        return json.dumps(v) if isinstance(v, str | list) else repr(float(v))

    lines = [f"{k} = {value(v)}" for k, v in d.items() if not isinstance(v, list) or not v or not isinstance(v[0], dict)]
    for k, v in d.items():
        if isinstance(v, list) and v and isinstance(v[0], dict):
            for box in v:
                lines += [f"[[{k}]]", *(f"{bk} = {value(bv)}" for bk, bv in box.items())]
    return "\n".join(lines) + "\n"


def _write(tmp_path, d: dict, name: str | None = None):
    p = tmp_path / f"{name or d['name']}.toml"
    p.write_text(_toml(d))
    return p


def test_the_shipped_files_give_the_specs_the_functions_gave():
    assert list(C.CONNECTORS)[:3] == ["rj45", "hdmi", "usb-a"]  # the panel's draw order
    for name, want in EXPECTED.items():
        assert get_spec(name) == want, name
    hdmi = get_spec("hdmi")
    # The bevels: the formula the TOML's comment gives, evaluated here, bit for bit.
    pw, ph, pb, sw, sh = 13.90, 4.45, 1.74, 14.00, 4.55
    sb = (sw / 2 + sh / 2) - (pw / 2 + ph / 2) + pb - 0.05 * 2**0.5
    assert [f.w for f in hdmi.fills] == [sb * 2**0.5] * 2 and hdmi.fills[0].w.hex() == "0x1.40468c4b27eb1p+1"
    assert [p.w for p in hdmi.plug[2:]] == [pb * 2**0.5] * 2 and hdmi.plug[3].cy == -ph / 2 + pb
    assert hdmi.clearance == pytest.approx((0.05e-3, 0.05e-3))
    assert get_spec("usb-a").inner_stop == pytest.approx(1e-3) and get_spec("rj45").inner_stop == pytest.approx(2e-3)
    assert get_spec("hdmi").inner_stop is None


def test_a_spec_crosses_the_protocol_as_data_unchanged():
    """The policy host builds its spec from EpisodeStart.connector alone."""
    state = P.ArmState(t=0.0, q=np.zeros(9), X_WT=np.eye(4), R_WF=np.eye(3))
    for name in EXPECTED:
        s = get_spec(name)
        start = P.EpisodeStart(episode=0, socket=name, connector=spec_data(s), cell={}, X_panel_s_cad=[], port_types=[],
                               calibration=CellCalibration.nominal(), force_limit=40.0, dt=0.02, state=state)
        got = spec_from_data(P.decode(P.encode(start)).connector, "EpisodeStart.connector")
        assert got == s and [b.w.hex() for b in got.fills + got.plug] == [b.w.hex() for b in s.fills + s.plug]


def _mutated(path, value):
    """MINI with the field at ``path`` set to ``value`` (DEL: removed; one index past a list's end: appended)."""
    d = copy.deepcopy(MINI)
    *head, last = path
    t = d
    for k in head:
        t = t[k]
    if value is DEL:
        del t[last]
    elif isinstance(t, list) and last == len(t):
        t.append(value)
    else:
        t[last] = value
    return d


DEL = object()
BAD = [
    (("chamfer_mm",), DEL, "missing field 'chamfer_mm'"),
    (("colour",), [1.0, 1.0, 1.0, 1.0], "unknown field 'colour'"),
    (("opening", 0, "depth"), 3.0, "opening[0]: unknown field 'depth'"),
    (("plug", 0, "h"), DEL, "plug[0]: missing field 'h'"),
    (("insertion_depth_mm",), "8", "insertion_depth_mm: expected a finite number in (0.0, inf)"),
    (("plug_mass_kg",), True, "plug_mass_kg: expected a finite number"),
    (("chamfer_mm",), -0.3, "chamfer_mm = -0.3: must be in (0.0, inf)"),
    (("opening", 0, "w"), 0.0, "opening[0].w = 0.0: must be in (0.0, inf)"),
    (("overmold_mm",), [14.0, 7.0], "overmold_mm: expected a list of 3 numbers"),
    (("shell_rgba", 1), 1.2, "shell_rgba[1] = 1.2: must be in [0.0, 1.0]"),
    (("plug_rgba", 0), -0.1, "plug_rgba[0] = -0.1: must be in [0.0, 1.0]"),
    (("opening",), [], "opening: expected a list of at least 1 box"),
    # zero and negative clearance: the plug's main body is not smaller than the opening's
    (("plug", 0, "w"), 10.0, "plug: its main body 10.0 x 3.9 mm is not smaller than the opening's main body"),
    (("plug", 0, "h"), 4.1, "clearance per side must be > 0"),
    # a plug larger than the opening elsewhere than its main body
    (("plug", 1), {"cx": 0.0, "cy": 2.1, "w": 2.0, "h": 0.6, "z0": 1.0}, "plug[1] is larger than the opening"),
    (("plug", 0, "angle"), 30.0, "plug: no main body"),
    (("opening", 0, "cx"), 0.5, "opening[0] (the main body) must be centred on the socket origin"),
    (("opening", 0, "angle"), 10.0, "opening[0]: opening boxes are axis-aligned"),
    # a notch inside the main body, one off its edges, one overlapping another notch
    (("opening", 1), {"cx": 0.0, "cy": 0.5, "w": 2.0, "h": 1.0}, "opening[1] is a notch: it must meet the main body's top"),
    (("opening", 1), {"cx": 0.0, "cy": 3.0, "w": 2.0, "h": 1.0}, "opening[1] is a notch"),
    (("opening", 1), {"cx": 5.5, "cy": 2.0, "w": 2.0, "h": 1.0}, "lie within its width"),
    # a fill wholly in the wall, one in the plug's way, one below the back stop
    (("fills",), [{"cx": 0.0, "cy": 4.0, "w": 2.0, "h": 1.0}], "fills[0] lies outside the opening"),
    (("fills",), [{"cx": 0.0, "cy": 1.5, "w": 2.0, "h": 0.5, "z0": 2.0}], "plug[0] overlaps fills[0]"),
    (("fills",), [{"cx": 0.0, "cy": 0.0, "w": 2.0, "h": 0.5, "z0": 8.0}], "fills[0]: z0 = 8.0"),
    (("name",), "Mini Port", "name = 'Mini Port'"),
    (("source",), "", "source: expected the drawing's citation"),
    (("cell_mm",), [10.0, 10.0], "cell_mm = [10.0, 10.0]: the panel cell must hold the chamfered opening"),
]


@pytest.mark.parametrize("path,value,msg", BAD, ids=[m[:40] for *_, m in BAD])
def test_a_bad_spec_file_is_refused_naming_the_file_and_the_field(tmp_path, path, value, msg):
    assert load_spec_file(_write(tmp_path, MINI)) == spec_from_data(MINI, "x")  # the base is good
    p = _write(tmp_path, _mutated(path, value), "mini")
    with pytest.raises(InputError) as e:
        load_spec_file(p)
    assert str(e.value).startswith(f"{p}: ") and msg in str(e.value), str(e.value)


def test_two_notches_that_overlap_are_refused(tmp_path):
    d = copy.deepcopy(MINI)
    d["opening"] += [{"cx": -1.0, "cy": 2.3, "w": 2.0, "h": 0.6}, {"cx": 0.5, "cy": 2.3, "w": 2.0, "h": 0.6}]
    with pytest.raises(InputError, match=r"opening\[2\] overlaps opening\[1\]"):
        load_spec_file(_write(tmp_path, d))
    d["opening"][2]["cx"] = 1.0  # side by side, touching: two notches
    assert len(load_spec_file(_write(tmp_path, d)).opening) == 3


def test_a_file_that_is_not_toml_or_misnamed_is_refused(tmp_path):
    p = tmp_path / "mini.toml"
    p.write_text("name = \n")
    with pytest.raises(InputError, match="not a valid TOML file"):
        load_spec_file(p)
    with pytest.raises(InputError, match=r"name = 'mini': must be the file's name without \.toml \('other'\)"):
        load_spec_file(_write(tmp_path, MINI, "other"))


@pytest.fixture
def registry(monkeypatch):
    """The registry as shipped, restored after the test."""
    monkeypatch.setattr(C, "CONNECTORS", dict(C.CONNECTORS))
    monkeypatch.setattr(C, "_SPEC_FILES", dict(C._SPEC_FILES))
    monkeypatch.setattr(C, "_LOADED_DIRS", set(C._LOADED_DIRS))
    return C


def test_a_users_directory_adds_its_types_after_the_shipped_ones(tmp_path, registry):
    _write(tmp_path, MINI)
    _write(tmp_path, dict(MINI, name="abc"))
    assert registry.add_connectors(tmp_path) == ["abc", "mini"]
    assert list(registry.CONNECTORS) == ["rj45", "hdmi", "usb-a", "usb-c", "displayport", "abc", "mini"]
    assert registry.get_spec("mini") == spec_from_data(MINI, "x")
    assert registry.add_connectors(tmp_path) == []  # once per directory


def test_a_name_clash_names_both_files_and_adds_nothing(tmp_path, registry):
    _write(tmp_path, MINI)
    _write(tmp_path, dict(MINI, name="hdmi"))
    with pytest.raises(InputError) as e:
        registry.add_connectors(tmp_path)
    assert str(e.value) == (f"{tmp_path / 'hdmi.toml'}: connector type 'hdmi' is already defined by "
                            f"{C.SPEC_DIR / 'hdmi.toml'}")
    assert list(registry.CONNECTORS) == ["rj45", "hdmi", "usb-a", "usb-c", "displayport"]
    with pytest.raises(InputError, match="no such directory"):
        registry.add_connectors(tmp_path / "absent")


def _vfi(args, cwd, env=None):
    env = dict(os.environ if env is None else env)
    env["PYTHONPATH"] = os.pathsep.join(filter(None, (ROOT, env.get("PYTHONPATH"))))
    env.pop(C.ENV_VAR, None)
    return subprocess.run([sys.executable, "-m", "vfi.cli", *args], cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=600)


def test_a_bad_users_spec_is_a_cli_error_before_anything_is_written(tmp_path):
    specs = tmp_path / "specs"
    specs.mkdir()
    _write(specs, dict(MINI, plug_rgba=[0.7, 0.7, 2.0, 1.0]))
    out = tmp_path / "t.jsonl"
    r = _vfi(["trial", "--socket", "mini", "--episodes", "1", "--out", str(out), "--connectors", str(specs)], tmp_path)
    assert r.returncode == 2, r.stderr[-2000:]
    assert r.stderr.strip() == f"vfi: error: {specs / 'mini.toml'}: plug_rgba[2] = 2.0: must be in [0.0, 1.0]"
    assert not out.exists()


@pytest.mark.sim
def test_a_users_made_up_type_seats_in_one_oracle_trial_from_a_fresh_process(tmp_path):
    """A scratch directory outside the repository, one spec file, the
    command a user runs: the panel places the new type beside the shipped
    ones and the oracle seats it."""
    specs = tmp_path / "my_connectors"
    specs.mkdir()
    _write(specs, MINI)
    out = tmp_path / "mini.jsonl"
    r = _vfi(["trial", "--policy", "oracle", "--socket", "mini", "--episodes", "1", "--seed", "1000", "--out", str(out),
              "--connectors", str(specs)], tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    (rec,) = [json.loads(line) for line in out.read_text().splitlines()]
    assert rec["config"]["socket"] == "mini" and {"mini", "rj45", "hdmi", "usb-a"} <= set(rec["ports"])
    assert rec["success"], rec
    assert rec["seat_depth_mm"] == pytest.approx(8.0, abs=0.3)


@pytest.mark.sim
def test_a_users_type_reaches_the_campaigns_process_workers(tmp_path):
    """The workers are fresh spawned interpreters: they load the type from
    VFI_CONNECTORS, which the command line's --connectors set."""
    specs = tmp_path / "my_connectors"
    specs.mkdir()
    _write(specs, MINI)
    r = _vfi(["campaign", "--policies", "oracle", "--sockets", "mini", "--episodes", "1", "--workers", "2",
              "--out", str(tmp_path / "c"), "--connectors", str(specs)], tmp_path)
    assert r.returncode == 0, r.stderr[-3000:]
    assert json.loads(r.stdout.splitlines()[-1])["summary"]["oracle/mini"]["success"] == 1


@pytest.mark.sim
def test_the_new_connector_path_runs_end_to_end_at_its_smallest_size(tmp_path):
    """docs/new_connector.md, as scripts/new_connector.sh runs it at its
    smallest size: detector data and training with the new class, the stereo
    calibration's per-rim zero of the new type, vision-labelled presses and
    the force network, and a vision-force trial that reads all of them from
    the scratch directories (nothing in the repository is written)."""
    import torch

    from calibration.stereo import StereoCalibration
    from vfi.force.network import load_force_net
    from vfi.provenance import sha256

    specs, out = tmp_path / "specs", tmp_path / "run"
    specs.mkdir()
    _write(specs, MINI)
    env = dict(os.environ, VFI=os.path.join(os.path.dirname(sys.executable), "vfi"))
    env.pop(C.ENV_VAR, None)
    r = subprocess.run(["bash", os.path.join(ROOT, "scripts", "new_connector.sh"), str(specs), "mini", str(out), "small"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=1200)
    assert r.returncode == 0, r.stderr[-3000:]
    steps = [line.split("\t")[0] for line in (out / "times.tsv").read_text().splitlines()]
    assert steps == ["detector data", "detector training", "stereo calibration", "force data", "force network", "trial"]
    ck = torch.load(out / "models" / "detector.pt", weights_only=True)
    assert ck["meta"]["types"] == ["rj45", "hdmi", "usb-a", "usb-c", "displayport", "mini"]
    assert "mini" in StereoCalibration.load(str(out / "calib" / "stereo.json")).zeros
    load_force_net(str(out / "models" / "force_mini.pt"))
    (rec,) = [json.loads(line) for line in (out / "trial.jsonl").read_text().splitlines()]
    assert rec["config"]["policy"] == "vision-force" and rec["config"]["socket"] == "mini"
    # The trial read the user's models and calibration, not the shipped ones.
    for name in ("detector.pt", "force_mini.pt"):
        assert rec["config"]["checkpoints"][name] == sha256(str(out / "models" / name))
    assert rec["config"]["calib_dir"] == str(out / "calib")
