"""check_recording.py on recordings built here with mcap's Python writer (no `hmas` needed):
a conforming one passes, and each kind of damage is caught and named."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import jsonschema
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from check_recording import REPO, SCHEMA_DIR, CheckError, check_recording, load_schema  # noqa: E402
from synthetic import write_recording  # noqa: E402

FIG3 = REPO / "scenarios" / "paper-fig3.toml"
FIG1 = REPO / "scenarios" / "paper-fig1.toml"
OCTA = REPO / "scenarios" / "octahedron-box.toml"
SCRIPT = Path(__file__).resolve().parent / "check_recording.py"


def problems(path: Path, scenario: Path = FIG3, **kw) -> str:
    with pytest.raises(CheckError) as err:
        check_recording(path, scenario, jobs=1, **kw)
    return str(err.value)


@pytest.mark.parametrize("scenario", [FIG3, FIG1, OCTA], ids=lambda p: p.stem)
def test_conforming_recording_passes(tmp_path, scenario):
    out = write_recording(tmp_path / "ok.mcap", scenario, ticks=300)
    report = check_recording(out, scenario, expect_complete=True, jobs=1)
    assert report.counts == {"/hmas/state": 301, "/hmas/metrics": 301, "/hmas/events": 1, "/foxglove/scene": 31}
    assert report.summary_line() == "checked 634 messages on 4 channels"
    assert report.attachment == scenario.read_bytes()
    assert report.state_ticks == list(range(301))


def test_worker_processes_find_the_same(tmp_path):
    def bad(topic, msg):
        if topic == "/hmas/metrics" and msg["tick"] == 7:
            msg["penetrations"] = -1
        return msg

    out = write_recording(tmp_path / "bad.mcap", FIG3, ticks=5000, hook=bad)
    with pytest.raises(CheckError) as one:
        check_recording(out, FIG3, jobs=1)
    with pytest.raises(CheckError) as two:
        check_recording(out, FIG3, jobs=2)
    assert one.value.problems == two.value.problems
    assert "tick 7: does not validate against hmas.Metrics at penetrations" in str(two.value)


def test_cli_summary_and_exit_codes(tmp_path):
    good = write_recording(tmp_path / "ok.mcap", FIG3, ticks=20)
    run = subprocess.run(
        [sys.executable, SCRIPT, good, "--scenario", FIG3, "--expect-complete"], capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "checked 46 messages on 4 channels"
    cut = write_recording(tmp_path / "cut.mcap", FIG3, ticks=2000, finish=False)
    run = subprocess.run([sys.executable, SCRIPT, cut, "--scenario", FIG3], capture_output=True, text=True)
    assert run.returncode == 1
    assert "truncated" in run.stderr


def test_truncated_file_is_refused(tmp_path):
    cut = write_recording(tmp_path / "cut.mcap", FIG3, ticks=2000, finish=False)
    assert "does not read to its end (truncated or corrupt)" in problems(cut)


def test_missing_summary_fails_only_expect_complete(tmp_path):
    from mcap.writer import Writer

    out = tmp_path / "nosummary.mcap"
    # A file with a footer but no summary section (summary_start 0): readable, not complete.
    orig = Writer.__init__

    def no_summary(self, *a, **kw):
        kw.update(repeat_channels=False, repeat_schemas=False, use_statistics=False, use_summary_offsets=False)
        from mcap.writer import IndexType

        kw["index_types"] = IndexType.NONE
        orig(self, *a, **kw)

    Writer.__init__ = no_summary
    try:
        write_recording(out, FIG3, ticks=30)
    finally:
        Writer.__init__ = orig
    check_recording(out, FIG3, jobs=1)
    assert "no summary section" in problems(out, expect_complete=True)


def test_missing_required_field(tmp_path):
    def drop(topic, msg):
        if topic == "/foxglove/scene":
            del msg["entities"][0]["frame_locked"]
        return msg

    out = write_recording(tmp_path / "x.mcap", FIG3, ticks=30, hook=drop)
    text = problems(out)
    assert "does not validate against foxglove.SceneUpdate at entities/0" in text
    assert "'frame_locked' is a required property" in text


def test_nsec_out_of_range(tmp_path):
    def bad(topic, msg):
        if topic == "/foxglove/scene":
            msg["entities"][0]["timestamp"]["nsec"] = 1_000_000_000
        return msg

    text = problems(write_recording(tmp_path / "x.mcap", FIG3, ticks=30, hook=bad))
    assert "entities/0/timestamp/nsec" in text


def test_unknown_field_in_hmas_message(tmp_path):
    def extra(topic, msg):
        if topic == "/hmas/state":
            msg["speed"] = 1.0
        return msg

    text = problems(write_recording(tmp_path / "x.mcap", FIG3, ticks=5, hook=extra))
    assert "hmas.State" in text and "'speed' was unexpected" in text


def test_refused_event_must_have_empty_to(tmp_path):
    def bad(topic, msg):
        if topic == "/hmas/events":
            msg["to"] = "line"
        return msg

    text = problems(write_recording(tmp_path / "x.mcap", FIG3, ticks=30, hook=bad))
    assert "hmas.Event at to" in text


def test_wrong_dimension_and_ids(tmp_path):
    def bad(topic, msg):
        if topic == "/hmas/state" and msg["tick"] == 3:
            msg["agents"][0]["x"] = [0.0, 0.0, 0.0]
            msg["agents"][1]["id"] = 7
        return msg

    text = problems(write_recording(tmp_path / "x.mcap", FIG3, ticks=5, hook=bad))
    assert "tick 3: agent ids [1, 7, 3, 4], expected 1..4" in text
    assert "agent 1 x has 3 components, dim is 2" in text


def test_log_time_must_be_t(tmp_path):
    text = problems(write_recording(tmp_path / "x.mcap", FIG3, ticks=5, log_time_offset=1))
    assert "/hmas/state message 1 (log_time 1) tick 0: log_time 1 != round(t * 1e9) = 0" in text


def test_log_time_must_not_go_back(tmp_path):
    def swap(topic, msg):
        if topic == "/hmas/state" and msg["tick"] == 4:
            msg["tick"], msg["t"] = 2, 0.002
        return msg

    text = problems(write_recording(tmp_path / "x.mcap", FIG3, ticks=6, hook=swap, log_time_offset=0))
    assert "tick 2 does not follow tick 3" in text


def test_null_clearance_needs_no_obstacles(tmp_path):
    def null(topic, msg):
        if topic == "/hmas/metrics":
            msg["min_clearance"] = None
        return msg

    text = problems(write_recording(tmp_path / "x.mcap", FIG3, ticks=3, hook=null))
    assert "min_clearance is null but the scenario has 2 obstacle(s)" in text


def test_nan_is_not_json(tmp_path):
    def nan(topic, msg):
        if topic == "/hmas/metrics" and msg["tick"] == 1:
            msg["phi"] = float("nan")
        return msg

    text = problems(write_recording(tmp_path / "x.mcap", FIG3, ticks=3, hook=nan))
    assert "/hmas/metrics message 2 (log_time 1000000): not JSON: NaN" in text


def test_attachment_must_be_the_scenario(tmp_path):
    out = write_recording(tmp_path / "x.mcap", FIG3, ticks=3, attachment=FIG3.read_bytes() + b"\n")
    assert "attachment 'scenario.toml'" in problems(out)


def test_metadata_sha256(tmp_path):
    out = write_recording(tmp_path / "x.mcap", FIG3, ticks=3, metadata={"version": "1", "scenario_sha256": "0" * 64})
    assert "metadata scenario_sha256 " in problems(out)
    out = write_recording(tmp_path / "y.mcap", FIG3, ticks=3, metadata={"scenario_sha256": hashlib.sha256(FIG3.read_bytes()).hexdigest()})
    assert "metadata 'hmas' has no 'version'" in problems(out)


def test_embedded_schema_must_be_the_vendored_one(tmp_path):
    schema = json.loads((SCHEMA_DIR / "foxglove" / "SceneUpdate.json").read_text())
    schema["required"] = ["entities"]
    out = write_recording(
        tmp_path / "x.mcap", FIG3, ticks=3, schema_override={"foxglove.SceneUpdate": json.dumps(schema).encode()}
    )
    assert "the schema foxglove.SceneUpdate embedded in the file differs from recorder/schemas/foxglove/SceneUpdate.json" in problems(out)


def test_missing_channel(tmp_path):
    def no_events(topic, msg):
        return None if topic == "/hmas/events" else msg

    # An events channel with no message is fine ...
    check_recording(write_recording(tmp_path / "x.mcap", FIG3, ticks=3, hook=no_events), FIG3, jobs=1)
    # ... a state channel with none is not.
    def no_state(topic, msg):
        return None if topic == "/hmas/state" else msg

    assert "/hmas/state has no message" in problems(write_recording(tmp_path / "y.mcap", FIG3, ticks=3, hook=no_state))


@pytest.mark.parametrize(
    "name", [p.stem for p in sorted((SCHEMA_DIR / "hmas").glob("*.json"))] + ["foxglove.SceneUpdate", "foxglove.FrameTransform"]
)
def test_schemas_are_valid_json_schemas(name):
    schema, _validator = load_schema(name)  # check_schema() runs inside
    assert schema["title"] == name
    assert schema["type"] == "object"


def test_hmas_schemas_are_closed_and_fully_required():
    for path in sorted((SCHEMA_DIR / "hmas").glob("*.json")):
        schema = json.loads(path.read_text())
        assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema", path.name
        if schema["title"] == "hmas.Latency":
            assert schema["required"] == ["tick"]
            continue

        def walk(node, where):
            if node.get("type") == "object":
                assert node.get("additionalProperties") is False, f"{path.name} {where}"
                assert set(node["required"]) == set(node["properties"]), f"{path.name} {where}"
                for key, sub in node["properties"].items():
                    walk(sub, f"{where}.{key}")
            if node.get("type") == "array":
                walk(node["items"], f"{where}[]")

        walk(schema, schema["title"])


def test_foxglove_schemas_are_the_packaged_ones():
    """The vendored files are named as SOURCE.md says, with the titles Foxglove gives them."""
    source = (SCHEMA_DIR / "foxglove" / "SOURCE.md").read_text()
    assert "@foxglove/schemas" in source and "2.1.0" in source and "MIT" in source
    for path in sorted((SCHEMA_DIR / "foxglove").glob("*.json")):
        schema = json.loads(path.read_text())
        assert schema["title"] == f"foxglove.{path.stem}", path.name
        assert path.stem in source, f"SOURCE.md does not list {path.name}"
        jsonschema.validators.validator_for(schema).check_schema(schema)
