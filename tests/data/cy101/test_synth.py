"""The synthetic exploration generator: layout, determinism, and physics that the streams agree on."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
import soundfile

from mmnet.data.cy101.behaviors import behavior
from mmnet.data.cy101.layout import read_torques
from mmnet.data.cy101.synth.generate import ExploreSettings, _write_table, cy101_object_names, generate
from mmnet.data.cy101.synth.motion import simulate
from mmnet.data.cy101.synth.objects import PROTOTYPES, draw_object
from mmnet.data.synth.__main__ import main as synth_main
from tests.data.cy101.fixtures import TINY


def _tree_digest(root, pattern="**/*") -> str:
    h = hashlib.sha256()
    for path in sorted(p for p in root.glob(pattern) if p.is_file() and p.name != "synth_manifest.json"):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def test_layout_matches_cy101(tiny_root):
    rc = tiny_root / "rc_data"
    assert (rc / "no_object" / "trial_1" / "exec_1" / "hold").is_dir()
    hold = rc / "ball_base" / "trial_1" / "exec_1" / "hold"
    wavs = list((hold / "hearing").glob("*.wav"))
    assert len(wavs) == 1
    assert len(wavs[0].stem) == 19 and wavs[0].stem.isdigit()  # a nanosecond timestamp
    info = soundfile.info(str(wavs[0]))
    assert (info.channels, info.samplerate) == (2, 44100)
    torque_lines = (hold / "proprioception" / "ttrq0.txt").read_text().splitlines()
    position_lines = (hold / "proprioception" / "cpos0.txt").read_text().splitlines()
    assert len(torque_lines) == len(position_lines)
    assert [len(line.split("\t")) for line in torque_lines[:3]] == [8, 8, 8]
    assert len(position_lines[0].split("\t")) == 4
    stamps = np.array([int(line.split("\t")[0]) for line in torque_lines])
    assert np.all(np.diff(stamps) >= 0)
    assert 450 < 1e9 / np.median(np.diff(stamps)) < 550
    parts = sorted(p.name for p in tiny_root.glob("vision_data_part*"))
    assert parts == [f"vision_data_part{i}" for i in range(1, 5)]
    frames = list(tiny_root.glob("vision_data_part*/ball_base/trial_1/exec_1/hold/*.jpg"))
    assert 10 <= len(frames) <= 14
    # look records vision only
    assert not (rc / "ball_base" / "trial_1" / "exec_1" / "look").exists()
    assert len(list(tiny_root.glob("vision_data_part*/ball_base/trial_1/exec_1/look/*.jpg"))) == 2


def test_same_seed_same_bytes_and_behaviors_generate_independently(tiny_root, tmp_path):
    alone = tmp_path / "alone"
    generate(alone, TINY, [behavior("tap")], workers=2, progress=False)
    assert _tree_digest(alone, "**/tap/**/*") == _tree_digest(tiny_root, "**/tap/**/*")
    other = tmp_path / "other"
    generate(
        other, ExploreSettings(**{**TINY.__dict__, "seed": 1}), [behavior("tap")], workers=1, progress=False
    )
    assert _tree_digest(other, "**/tap/**/*") != _tree_digest(tiny_root, "**/tap/**/*")


def test_tables_are_written_as_cy101_writes_them(tmp_path):
    """A line per sample: the integer ns stamp, then each value to 5 decimals, tab-separated."""
    path = tmp_path / "ttrq0.txt"
    stamps = np.array([1_382_000_000_000_000_000, 1_382_000_000_002_000_123])
    _write_table(path, stamps, np.array([[0.1, -2.5], [3.14159265, 0.0]], np.float32))
    assert path.read_text() == (
        "1382000000000000000\t0.10000\t-2.50000\n1382000000002000123\t3.14159\t0.00000\n"
    )


def test_manifest_records_completed_behaviors_and_refuses_other_settings(tiny_root, tmp_path):
    manifest = json.loads((tiny_root / "synth_manifest.json").read_text())
    assert manifest["behaviors"] == sorted(["hold", "tap", "look"])
    with pytest.raises(ValueError, match="other settings"):
        generate(tiny_root, ExploreSettings(seed=5, trials=1), [behavior("hold")], progress=False)
    assert generate(tiny_root, TINY, [behavior("hold")], progress=False) == {}  # complete: nothing to do


def test_cli_writes_the_requested_behaviors(tmp_path, capsys):
    out = tmp_path / "cli"
    code = synth_main(
        [
            "explore",
            "--out",
            str(out),
            "--behaviors",
            "grasp",
            "--objects-per-category",
            "1",
            "--trials",
            "1",
            "--categories",
            "egg",
            "--quiet",
            "--workers",
            "1",
        ]
    )
    assert code == 0
    assert "grasp:" in capsys.readouterr().out
    assert sorted(p.name for p in (out / "rc_data").iterdir()) == ["egg_cardboard", "no_object"]
    assert synth_main(["explore", "--out", str(out), "--behaviors", "dance", "--quiet"]) == 2


def test_default_objects_are_the_real_cy101_names():
    names = ExploreSettings().objects()
    assert names == cy101_object_names()
    assert len(names) == 100
    assert sorted({n.partition("_")[0] for n in names}) == sorted(PROTOTYPES)


def test_drop_bounces_by_stiffness_and_press_deforms_by_compliance():
    rng = np.random.default_rng(0)
    ball = draw_object("ball_base", rng)
    plush = draw_object("bigstuffedanimal_bear", rng)
    timber = draw_object("timber_square", rng)
    bouncy = simulate("low_drop", ball, 2.2, np.random.default_rng(1))
    dull = simulate("low_drop", plush, 2.2, np.random.default_rng(1))
    assert len(bouncy.impacts) > len(dull.impacts) >= 1
    soft = simulate("crush", plush, 4.9, np.random.default_rng(2)).squash.max()
    rigid = simulate("crush", timber, 4.9, np.random.default_rng(2)).squash.max()
    assert soft > 20 * rigid


def test_heavier_objects_load_the_arm_more(tmp_path):
    generate(
        tmp_path,
        ExploreSettings(objects_per_category=1, trials=1, categories=("can", "weight")),
        [behavior("hold")],
        workers=1,
        progress=False,
    )
    loads = {}
    for name in ("can_arizona", "weight_1"):
        _, torques = read_torques(
            tmp_path / "rc_data" / name / "trial_1" / "exec_1" / "hold" / "proprioception" / "ttrq0.txt"
        )
        loads[name] = torques[:, 1].mean()
    empty = (
        tmp_path / "rc_data" / "no_object" / "trial_1" / "exec_1" / "hold" / "proprioception" / "ttrq0.txt"
    )
    loads["no_object"] = read_torques(empty)[1][:, 1].mean()
    # gravity of the load reduces the shoulder torque, monotonically in mass (20 g can, 800 g weight)
    assert loads["no_object"] > loads["can_arizona"] > loads["weight_1"] + 1.0


def _generate_hold(root, results=None):
    timings = generate(
        root,
        ExploreSettings(objects_per_category=2, trials=1, categories=("egg",)),
        [behavior("hold")],
        workers=1,
        progress=False,
    )
    if results is not None:
        results.put(timings)


def test_parallel_jobs_on_a_fresh_root_generate_it_once(tmp_path):
    import multiprocessing

    shared = tmp_path / "shared"
    context = multiprocessing.get_context("fork")
    results = context.Queue()
    jobs = [context.Process(target=_generate_hold, args=(shared, results)) for _ in range(2)]
    for job in jobs:
        job.start()
    for job in jobs:
        job.join(120)
    assert [job.exitcode for job in jobs] == [0, 0]
    assert sorted(len(results.get(timeout=5)) for _ in jobs) == [0, 1]  # one generated, one waited
    alone = tmp_path / "alone"
    _generate_hold(alone)
    assert _tree_digest(shared) == _tree_digest(alone)
    assert json.loads((shared / "synth_manifest.json").read_text())["behaviors"] == ["hold"]


def test_lookalike_groups_share_their_looks_and_differ_in_weight_or_contents():
    from mmnet.data.cy101.synth.objects import LOOKALIKES

    for group in LOOKALIKES:
        protos = [PROTOTYPES[c] for c in group]
        shapes = {p.shape for p in protos}
        assert len(shapes) == 1, group  # cylinders, bottles, boxes, cups, blobs, tubs
        for a, b in zip(protos, protos[1:], strict=False):
            heavier = max(a.mass_kg, b.mass_kg) / min(a.mass_kg, b.mass_kg)
            assert heavier > 1.5 or a.contents != b.contents or a.material != b.material, group
