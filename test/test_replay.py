"""The replay tool end to end: outputs, CSV layout, estimate bag, report, clear errors."""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
import stat

import pytest

from adhesion_sensor.core.parameters import load_params_file, settings_from
from adhesion_sensor.io.bagio import ESTIMATE_TOPIC, BagError, bag_topics, read_topics
from adhesion_sensor.io.replay_outputs import CSV_COLUMNS
from adhesion_sensor.tools.replay import main, run_replay

#: the replay writes its estimate bag and draws its plot in processes of its own
pytestmark = pytest.mark.ros


@pytest.fixture(scope="module")
def six_axle_replay(tmp_path_factory, bags, params_file):
    out = tmp_path_factory.mktemp("replay") / "six"
    report = run_replay(bags / "six_axles", params_file, out, storage="mcap")
    return out, report


def test_outputs_exist_and_are_complete(six_axle_replay):
    out, report = six_axle_replay
    assert sorted(p.name for p in out.iterdir()) == ["estimates", "estimates.csv",
                                                     "report.json", "report.png"]
    assert report["messages"] == 5000 and report["estimates_published"] == 5000
    assert json.loads((out / "report.json").read_text())["joints"] == [
        f"axle_{i}_motor_joint" for i in range(1, 7)]
    assert (out / "report.png").stat().st_size > 10_000


def test_csv_has_one_row_per_sample_per_joint(six_axle_replay):
    out, _ = six_axle_replay
    with (out / "estimates.csv").open() as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == CSV_COLUMNS
    assert len(rows) - 1 == 5000 * 6
    first = rows[1]
    assert float(first[0]) == pytest.approx(0.001) and first[1] == "axle_1_motor_joint"
    assert first[6] in ("0", "1") and first[7] in ("0", "1")
    valid = [row[7] for row in rows[1:]]
    assert valid[0] == "0" and valid[-1] == "1", "valid turns on once the observer converged"


def test_estimate_bag_matches_csv(six_axle_replay):
    out, _ = six_axle_replay
    assert bag_topics(out / "estimates") == {ESTIMATE_TOPIC: 5000}
    with (out / "estimates.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    msgs = [m.message for m in read_topics(out / "estimates", [ESTIMATE_TOPIC])]
    k = 6 * 2500 + 3
    msg = msgs[2500]
    assert msg.joint_names[3] == rows[k]["joint"]
    assert float(rows[k]["mu"]) == msg.mu[3]
    assert float(rows[k]["mu_dot"]) == msg.mu_dot[3]


def test_report_has_metrics_with_truth(six_axle_replay):
    _, report = six_axle_replay
    assert set(report["metrics"]) == set(report["joints"])
    assert all(m["mu_rmse"] < 0.003 for m in report["metrics"].values())
    assert report["rejections"] == {}
    assert report["findings"] == []


def test_existing_out_is_refused_unless_forced(bags, params_file, tmp_path, capsys):
    """An existing --out is not replaced silently; --force replaces it. The folder's mode
    follows the umask (not mkdtemp's 0700); printed and reported figures are rounded."""
    out = tmp_path / "o"
    out.mkdir()
    (out / "mine.txt").write_text("keep me")
    args = [str(bags / "case1_dry_to_wet"), "--params-file", str(params_file), "--out",
            str(out), "--no-plot"]
    assert main(args) == 2
    assert "exists" in capsys.readouterr().err and (out / "mine.txt").exists()
    old = os.umask(0o022)
    try:
        assert main([*args, "--force"]) == 0
    finally:
        os.umask(old)
    printed = capsys.readouterr().out
    assert not (out / "mine.txt").exists() and (out / "report.json").exists()
    assert stat.S_IMODE(out.stat().st_mode) == 0o755
    assert not re.search(r"\d\.\d{10,}", printed), printed
    report = (out / "report.json").read_text()
    assert not re.search(r"\d\.\d*(\d)\1{6,}\d\b", report), "float noise in report.json"


def test_missing_topic_lists_existing(bags, params_file, tmp_path, capsys):
    code = main([str(bags / "case1_dry_to_wet"), "--params-file", str(params_file),
                 "--out", str(tmp_path / "o"), "--topic", "/nope"])
    err = capsys.readouterr().err
    assert code == 2 and "/nope not in bag" in err and "/joint_states" in err
    assert not (tmp_path / "o").exists()


def test_corrupt_bag_names_the_file(bags, params_file, tmp_path, capsys):
    broken = tmp_path / "broken"
    shutil.copytree(bags / "case1_dry_to_wet", broken)
    db = next(broken.glob("*.db3"))
    data = db.read_bytes()
    db.write_bytes(data[: len(data) // 3])
    code = main([str(broken), "--params-file", str(params_file), "--out",
                 str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and str(broken) in err
    assert not (tmp_path / "o").exists(), "no half-written output may look finished"
    assert not list(tmp_path.glob(".o.partial.*")), "staging folder cleaned up"


@pytest.mark.parametrize("joints", [["front_joint", "rear_joint"],
                                    ["axle_1_motor_joint", "rear_joint"]])
def test_joints_not_in_the_recording_are_an_error_naming_its_joints(bags, params_file,
                                                                   tmp_path, capsys, joints):
    """Joint names the recording does not carry (all, or one of two): a clear error listing
    the recording's joints, and no output folder."""
    import yaml
    values = yaml.safe_load(params_file.read_text())
    next(iter(values.values()))["ros__parameters"]["joints"] = joints
    params = tmp_path / "p.yaml"
    params.write_text(yaml.safe_dump(values))
    code = main([str(bags / "case1_dry_to_wet"), "--params-file", str(params), "--out",
                 str(tmp_path / "o")])
    err = capsys.readouterr().err
    assert code == 2 and "rear_joint" in err, err
    assert "the recording's joints: axle_1_motor_joint" in err and "Traceback" not in err
    assert not (tmp_path / "o").exists()
    assert not list(tmp_path.glob(".o.partial.*"))


def test_a_misspelled_parameter_is_refused_with_the_right_spelling(bags, params_file,
                                                                    tmp_path, capsys):
    params = tmp_path / "p.yaml"
    params.write_text(params_file.read_text() + "    expected_rat: 500.0\n")
    code = main([str(bags / "case1_dry_to_wet"), "--params-file", str(params), "--out",
                 str(tmp_path / "o")])
    assert code == 2 and "did you mean 'expected_rate'?" in capsys.readouterr().err


def test_a_report_without_estimates_still_draws(tmp_path):
    """Nothing estimated (every sample rejected): report.png says so instead of failing."""
    from adhesion_sensor.tools.replay_report import draw_panels
    draw_panels(tmp_path / "report.png", [], "adhesion replay: empty")
    assert (tmp_path / "report.png").stat().st_size > 1000


def test_missing_bag_and_bad_params(bags, tmp_path, capsys):
    with pytest.raises(BagError, match="no such bag"):
        bag_topics(tmp_path / "none")
    params = tmp_path / "p.yaml"
    params.write_text("adhesion_observer:\n  ros__parameters:\n    motor_inertia: 40.0\n")
    code = main([str(bags / "case1_dry_to_wet"), "--params-file", str(params), "--out",
                 str(tmp_path / "o")])
    assert code == 2 and "gear_ratio" in capsys.readouterr().err
    params.write_text("other_node:\n  ros__parameters: {}\n")
    assert main([str(bags / "case1_dry_to_wet"), "--params-file", str(params), "--out",
                 str(tmp_path / "o")]) == 2
    assert "no 'adhesion_observer: ros__parameters:' section" in capsys.readouterr().err


def test_block_replay_equals_message_by_message(tmp_path, settings, monkeypatch):
    """Blocks with faults in them (NaN, gap, time going back) are taken as blocks, a message
    of another layout (an unknown joint) goes alone; the results and the counts equal a
    message-by-message run."""
    from test_block_gate import assert_same_outputs, message_by_message, replay_counting_blocks

    from adhesion_sensor.io.bagio import (
        JOINT_STATE,
        JOINT_STATES_TOPIC,
        BagWriter,
        joint_state_message,
    )

    names = ["axle_1_motor_joint", "axle_2_motor_joint"]
    with BagWriter(tmp_path / "faults", "sqlite3") as bag:
        bag.open(JOINT_STATES_TOPIC, JOINT_STATE)
        for k in range(1, 14000):
            t = k * 1e-3 + (0.3 if k > 7000 else 0.0) - (2.0 if k > 11000 else 0.0)
            pos = [40.0 * t, 41.0 * t]
            eff = [2000.0 + 5000.0 * t, 2000.0]
            joints = names
            if k == 5000:
                pos[0] = float("nan")
            if k == 9000:
                joints = [names[0], "pantograph_joint"]
            msg = joint_state_message(t, joints, pos, eff)
            bag.write(JOINT_STATES_TOPIC, JOINT_STATE, msg, k * 1_000_000)
    result, taken = replay_counting_blocks(tmp_path / "faults", settings, monkeypatch)
    assert taken and all(taken), "every block of the observed layout is taken"
    pipeline, reference = message_by_message(tmp_path / "faults", settings)
    assert pipeline.counts == result.pipeline.counts
    assert {"non_finite", "gap", "unknown_joint", "time_reset"} <= set(pipeline.counts)
    assert len(reference) == len(result.outputs) == pipeline.published
    assert_same_outputs(reference, result.outputs)
    health = {j: (h.samples, h.resets, h.last_reset_reason) for j, h in pipeline.health.items()}
    assert health == {j: (h.samples, h.resets, h.last_reset_reason)
                      for j, h in result.pipeline.health.items()}


def test_block_outputs_equal_message_outputs(tmp_path, bags, params_file, monkeypatch):
    """The block writer (bulk CDR, one-pass CSV) writes the same CSV text and the same
    estimate-bag bytes as the message-by-message writer."""
    from adhesion_sensor.core.pipeline import AdhesionPipeline
    from adhesion_sensor.io.bagio import open_reader

    def raw(bag):
        reader = open_reader(bag)
        try:
            return [(t, bytes(d)) for _, t, d in reader.messages()]
        finally:
            reader.close()

    for storage, background in (("sqlite3", True), ("mcap", False)):
        fast, slow = tmp_path / f"fast_{storage}", tmp_path / f"slow_{storage}"
        run_replay(bags / "six_axles", params_file, fast, storage=storage, plot=False,
                   background=background)
        with monkeypatch.context() as patch:
            patch.setattr(AdhesionPipeline, "process_block", lambda self, *a: None)
            run_replay(bags / "six_axles", params_file, slow, storage=storage, plot=False,
                       background=not background)
        assert (fast / "estimates.csv").read_text() == (slow / "estimates.csv").read_text()
        a, b = raw(fast / "estimates"), raw(slow / "estimates")
        assert len(a) == 5000 and a == b


def test_a_failing_bag_process_is_an_error(tmp_path, bags, params_file):
    """The estimate bag is written by a second process; when it cannot write, the replay
    reports it (OSError with that process's reason) instead of leaving a short bag behind."""
    from adhesion_sensor.io.replay_outputs import BackgroundWriter
    from adhesion_sensor.tools.replay_run import replay

    (tmp_path / "estimates").write_text("in the way")    # the bag directory cannot be made
    writer = BackgroundWriter(tmp_path, "sqlite3")
    with pytest.raises(OSError, match=r"(?s)estimates bag failed: .*exists already"):
        try:
            replay(bags / "case1_dry_to_wet", settings_from(load_params_file(params_file)),
                   keep_outputs=False, sink=writer)
        finally:
            writer.close()


def test_a_failing_csv_write_is_an_error(tmp_path, bags, params_file, monkeypatch):
    """estimates.csv is formatted and written by a thread; a write that fails there (here: a
    full disk) fails the replay with that error, and no output directory is left behind."""
    import pyarrow.csv

    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(pyarrow.csv, "write_csv", full_disk)
    out = tmp_path / "out"
    with pytest.raises(OSError, match="No space left"):
        run_replay(bags / "case1_dry_to_wet", params_file, out, plot=False)
    assert not out.exists() and list(tmp_path.iterdir()) == []


def test_background_plot_equals_the_plot_drawn_in_process(tmp_path, bags, params_file):
    """report.png from the plot process is the very picture ``plot_report`` draws."""
    from adhesion_sensor.tools.replay_report import plot_report
    from adhesion_sensor.tools.replay_run import replay

    out = tmp_path / "out"
    run_replay(bags / "case1_dry_to_wet", params_file, out)
    result = replay(bags / "case1_dry_to_wet", settings_from(load_params_file(params_file)))
    plot_report(tmp_path / "here.png", result.series, result.truth,
                "adhesion replay: case1_dry_to_wet")
    assert (out / "report.png").read_bytes() == (tmp_path / "here.png").read_bytes()


def test_a_failing_plot_process_is_an_error(tmp_path, bags, params_file, monkeypatch):
    """A plot that cannot be drawn fails the command (OSError with the plot process's reason)
    and leaves no output folder behind."""
    from adhesion_sensor.tools import replay_report

    def broken(*args):
        raise RuntimeError("no canvas today")

    monkeypatch.setattr(replay_report, "draw_panels", broken)   # inherited by the fork
    out = tmp_path / "out"
    with pytest.raises(OSError, match=r"(?s)drawing report\.png failed: .*no canvas today"):
        run_replay(bags / "case1_dry_to_wet", params_file, out)
    assert not out.exists()


def test_report_plot_time_runs_from_the_bag_start(bags, params_file):
    """report.png's time axis: seconds from the bag's first stamp, whatever the stamps are
    (a wall-clock recording's 1.7e9 s would leave the axis unreadable)."""
    from adhesion_sensor.tools.replay_report import plot_panels
    from adhesion_sensor.tools.replay_run import replay

    result = replay(bags / "case1_dry_to_wet", settings_from(load_params_file(params_file)))
    offset = 1.7e9
    for s in result.series.values():
        s.stamp = [t + offset for t in s.stamp]
    first = min(s.stamp[0] for s in result.series.values())
    panel = plot_panels(result.series, {})[0]
    t = panel["rows"][0][0][0]
    assert panel["start"] == first and t.min() == 0.0 and t.max() < 60.0


def test_a_coarse_encoder_is_a_finding_of_the_report(tmp_path, params_file, capsys):
    """An angle in steps of 2 pi / 256 (plausibility.MIN_ENCODER_COUNTS is 512): report.json
    lists the finding and the command prints it; the shipped bags have none."""
    import math

    from adhesion_sensor.io.bagio import (
        JOINT_STATE,
        JOINT_STATES_TOPIC,
        BagWriter,
        joint_state_message,
    )

    q = 2 * math.pi / 256
    with BagWriter(tmp_path / "coarse", "sqlite3") as bag:
        bag.open(JOINT_STATES_TOPIC, JOINT_STATE)
        for k in range(1, 3000):
            t = k * 1e-3
            msg = joint_state_message(t, ["axle_1_motor_joint"], [math.floor(40.0 * t / q) * q],
                                      [2000.0])
            bag.write(JOINT_STATES_TOPIC, JOINT_STATE, msg, k * 1_000_000)
    out = tmp_path / "out"
    assert main([str(tmp_path / "coarse"), "--params-file", str(params_file), "--out",
                 str(out), "--no-plot"]) == 0
    findings = json.loads((out / "report.json").read_text())["findings"]
    assert [(f["code"], f["joint"]) for f in findings] == [("coarse_encoder",
                                                            "axle_1_motor_joint")]
    assert "warning: axle_1_motor_joint: encoder of 256 counts" in capsys.readouterr().out


def test_the_last_line_names_the_report(bags, params_file, tmp_path, capsys):
    out = tmp_path / "out"
    assert main([str(bags / "case1_dry_to_wet"), "--params-file", str(params_file),
                 "--out", str(out)]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("report: ") and str(out / "report.png") in last
