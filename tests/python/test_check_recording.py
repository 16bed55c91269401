"""check_recording.py on recordings built here with mcap's Python writer: a conforming one
passes, and each kind of damage is caught and named. The messages are protobuf, built from
the FileDescriptorSets of a short real run (the `schemas` fixture, conftest.py)."""

from __future__ import annotations

import hashlib
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
from google.protobuf.descriptor_pb2 import FieldDescriptorProto, FileDescriptorSet
from mcap.records import Schema

sys.path.insert(0, str(Path(__file__).resolve().parent))
from check_recording import (  # noqa: E402
    PROTO_FILE,
    REPO,
    CheckError,
    check_recording,
    check_schema,
    hmas_proto,
)
from synthetic import CHANNELS, write_recording  # noqa: E402

FIG3 = REPO / "scenarios" / "paper-fig3.toml"
FIG1 = REPO / "scenarios" / "paper-fig1.toml"
OCTA = REPO / "scenarios" / "octahedron-box.toml"
SCRIPT = Path(__file__).resolve().parent / "check_recording.py"
# An unknown field: number 99, varint 1.
UNKNOWN_FIELD = b"\x98\x06\x01"


def problems(path: Path, scenario: Path = FIG3, **kw) -> str:
    with pytest.raises(CheckError) as err:
        check_recording(path, scenario, **kw)
    return str(err.value)


def edited_fds(data: bytes, edit) -> bytes:
    """A FileDescriptorSet with `edit(fds)` applied."""
    fds = FileDescriptorSet.FromString(data)
    edit(fds)
    return fds.SerializeToString()


def hmas_message(fds: FileDescriptorSet, name: str):
    return next(m for fd in fds.file if fd.package == "hmas" for m in fd.message_type if m.name == name)


# --- conforming recordings -----------------------------------------------------------------


@pytest.mark.parametrize("scenario", [FIG3, FIG1, OCTA], ids=lambda p: p.stem)
def test_conforming_recording_passes(tmp_path, schemas, scenario):
    out = write_recording(tmp_path / "ok.mcap", scenario, schemas, ticks=300)
    report = check_recording(out, scenario, expect_complete=True)
    assert report.counts == {"/hmas/state": 301, "/hmas/metrics": 301, "/hmas/events": 1, "/foxglove/scene": 31}
    assert report.summary_line() == "checked 634 messages on 4 channels"
    assert report.attachment == scenario.read_bytes()
    assert report.state_ticks == list(range(301))
    assert report.schemas == dict(CHANNELS)
    assert report.run_metadata is not None and report.run_metadata["last_tick"] == "300"
    assert report.last_state["tick"] == 300 and len(report.last_state["agents"]) >= 4
    assert report.events[0]["outcome"] == "refused" and report.events[0]["to"] == ""
    # An absent optional field reads as None, never as a number.
    assert (report.last_metrics["min_clearance"] is None) == (scenario == FIG1)


def test_real_schemas_are_hmas_proto_and_foxglove(schemas):
    """The schemas the binary embeds pass the schema checks: the hmas.* set defines every
    message of hmas.proto field for field, the scene's is Foxglove's SceneUpdate.proto."""
    _pkg, messages = hmas_proto()
    assert set(messages) == {"State", "Agent", "Metrics", "Event", "Latency"}
    topics = dict(CHANNELS) | {"/hmas/latency": "hmas.Latency"}
    for topic, name in topics.items():
        assert check_schema(topic, Schema(id=1, name=name, encoding="protobuf", data=schemas[name])) == [], topic
    scene = FileDescriptorSet.FromString(schemas["foxglove.SceneUpdate"])
    names = [fd.name for fd in scene.file]
    assert "foxglove/SceneUpdate.proto" in names and "google/protobuf/timestamp.proto" in names, names


def test_cli_summary_and_exit_codes(tmp_path, schemas):
    good = write_recording(tmp_path / "ok.mcap", FIG3, schemas, ticks=20)
    run = subprocess.run(
        [sys.executable, SCRIPT, good, "--scenario", FIG3, "--expect-complete"], capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "checked 46 messages on 4 channels"
    cut = write_recording(tmp_path / "cut.mcap", FIG3, schemas, ticks=2000, finish=False)
    run = subprocess.run([sys.executable, SCRIPT, cut, "--scenario", FIG3], capture_output=True, text=True)
    assert run.returncode == 1
    assert "truncated" in run.stderr


# --- the file as a whole -------------------------------------------------------------------


def test_truncated_file_is_refused(tmp_path, schemas):
    cut = write_recording(tmp_path / "cut.mcap", FIG3, schemas, ticks=2000, finish=False)
    assert "does not read to its end (truncated or corrupt)" in problems(cut)


def test_missing_summary_fails_only_expect_complete(tmp_path, schemas, monkeypatch):
    from mcap.writer import IndexType, Writer

    out = tmp_path / "nosummary.mcap"
    # A file with a footer but no summary section (summary_start 0): readable, not complete.
    orig = Writer.__init__

    def no_summary(self, *a, **kw):
        kw.update(repeat_channels=False, repeat_schemas=False, use_statistics=False, use_summary_offsets=False)
        kw["index_types"] = IndexType.NONE
        orig(self, *a, **kw)

    monkeypatch.setattr(Writer, "__init__", no_summary)
    write_recording(out, FIG3, schemas, ticks=30)
    monkeypatch.undo()
    check_recording(out, FIG3)
    assert "no summary section" in problems(out, expect_complete=True)


# --- channels and schemas ------------------------------------------------------------------


def test_message_encoding_must_be_protobuf(tmp_path, schemas):
    out = write_recording(
        tmp_path / "x.mcap", FIG3, schemas, ticks=3, channel_override={"/hmas/state": {"message_encoding": "json"}}
    )
    text = problems(out)
    assert "/hmas/state: message encoding 'json', expected 'protobuf'" in text
    assert "mcap_protobuf has no decoder for message encoding 'json'" in text


def test_schema_encoding_must_be_protobuf(tmp_path, schemas):
    out = write_recording(
        tmp_path / "x.mcap", FIG3, schemas, ticks=3, channel_override={"/hmas/events": {"schema_encoding": "jsonschema"}}
    )
    assert "/hmas/events: schema encoding 'jsonschema', expected 'protobuf'" in problems(out)


def test_schema_name_must_be_the_topics(tmp_path, schemas):
    out = write_recording(
        tmp_path / "x.mcap", FIG3, schemas, ticks=3, channel_override={"/hmas/metrics": {"schema_name": "hmas.State"}}
    )
    assert "/hmas/metrics: schema 'hmas.State', expected 'hmas.Metrics'" in problems(out)


def test_schema_must_be_a_file_descriptor_set(tmp_path, schemas):
    out = write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=3, schema_override={"hmas.Event": b"\xff\xff\xff"})
    text = problems(out)
    assert "/hmas/events: the schema data of hmas.Event is not a FileDescriptorSet" in text
    assert "/hmas/events: mcap_protobuf cannot build a decoder from the schema hmas.Event" in text


def test_optional_field_must_stay_optional(tmp_path, schemas):
    """min_clearance as a plain double: a sentinel 0.0 would be indistinguishable from absent."""

    def plain(fds):
        m = hmas_message(fds, "Metrics")
        for f in m.field:
            if f.name == "min_clearance":
                f.proto3_optional = False
                f.ClearField("oneof_index")
            elif f.HasField("oneof_index"):
                f.oneof_index -= 1
        del m.oneof_decl[0]

    data = edited_fds(schemas["hmas.Metrics"], plain)
    out = write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=3, schema_override={"hmas.Metrics": data})
    text = problems(out)
    assert (
        f"/hmas/metrics: the schema's hmas.Metrics differs from {PROTO_FILE.relative_to(REPO)}: "
        "double min_clearance = 6 (hmas.proto: optional double min_clearance = 6)"
    ) in text


def test_field_type_and_number_must_be_hmas_proto(tmp_path, schemas):
    def change(fds):
        agent = hmas_message(fds, "Agent")
        next(f for f in agent.field if f.name == "x").type = FieldDescriptorProto.TYPE_FLOAT
        state = hmas_message(fds, "State")
        next(f for f in state.field if f.name == "formation").number = 13
        state.field.add(name="speed", number=6, type=FieldDescriptorProto.TYPE_DOUBLE, label=FieldDescriptorProto.LABEL_OPTIONAL)

    data = edited_fds(schemas["hmas.State"], change)
    out = write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=3, schema_override={"hmas.State": data})
    text = problems(out)
    assert "the schema's hmas.State differs from" in text
    assert "string formation = 13 (hmas.proto: string formation = 3)" in text
    assert "double speed = 6 is not in hmas.proto" in text
    assert "the schema's hmas.Agent differs from" in text
    assert "repeated float x = 2 (hmas.proto: repeated double x = 2)" in text


def test_scene_schema_must_be_foxglove(tmp_path, schemas):
    # Our own set under the scene's name: it does not define foxglove.SceneUpdate.
    out = write_recording(
        tmp_path / "x.mcap", FIG3, schemas, ticks=3, schema_override={"foxglove.SceneUpdate": schemas["hmas.State"]}
    )
    text = problems(out)
    assert "/foxglove/scene: the FileDescriptorSet of foxglove.SceneUpdate does not define the message foxglove.SceneUpdate" in text
    assert "mcap_protobuf cannot build a decoder from the schema foxglove.SceneUpdate" in text

    # Foxglove's set, renamed file: not the published SceneUpdate.proto.
    def rename(fds):
        for fd in fds.file:
            if fd.name == "foxglove/SceneUpdate.proto":
                fd.name = "scene.proto"

    data = edited_fds(schemas["foxglove.SceneUpdate"], rename)
    out = write_recording(tmp_path / "y.mcap", FIG3, schemas, ticks=3, schema_override={"foxglove.SceneUpdate": data})
    assert "foxglove.SceneUpdate is defined in 'scene.proto', not in Foxglove's 'foxglove/SceneUpdate.proto'" in problems(out)


def test_schema_must_be_self_contained(tmp_path, schemas):
    def drop(fds):
        keep = [fd for fd in fds.file if fd.name != "google/protobuf/timestamp.proto"]
        del fds.file[:]
        fds.file.extend(keep)

    data = edited_fds(schemas["foxglove.SceneUpdate"], drop)
    out = write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=3, schema_override={"foxglove.SceneUpdate": data})
    text = problems(out)
    assert "/foxglove/scene: the FileDescriptorSet of foxglove.SceneUpdate is not self-contained" in text
    assert "imports ['google/protobuf/timestamp.proto']" in text


def test_missing_channel(tmp_path, schemas):
    def no_events(topic, msg):
        return None if topic == "/hmas/events" else msg

    # An events channel with no message is fine ...
    check_recording(write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=3, hook=no_events), FIG3)

    # ... a state channel with none is not.
    def no_state(topic, msg):
        return None if topic == "/hmas/state" else msg

    out = write_recording(tmp_path / "y.mcap", FIG3, schemas, ticks=3, hook=no_state, closing=False)
    assert "/hmas/state has no message" in problems(out)


# --- messages ------------------------------------------------------------------------------


def test_message_that_does_not_decode(tmp_path, schemas):
    def garbage(topic, msg):
        if topic == "/hmas/metrics" and msg.tick == 2:
            return b"\xff\xff\xff\xff"
        return msg

    text = problems(write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=5, hook=garbage))
    assert "iter_decoded_messages() stopped after" in text and "DecodeError" in text


def test_unknown_field_in_hmas_message(tmp_path, schemas):
    def extra(topic, msg):
        if topic == "/hmas/state" and msg.tick == 1:
            return msg.SerializeToString() + UNKNOWN_FIELD
        if topic == "/hmas/state" and msg.tick == 2:
            msg.agents[1].MergeFromString(UNKNOWN_FIELD)
        return msg

    text = problems(write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=5, hook=extra))
    assert "/hmas/state message 2 (log_time 1000000): fields its schema hmas.State does not define: (top level): field number 99" in text
    assert "/hmas/state message 3 (log_time 2000000): fields its schema hmas.State does not define: agents[1]: field number 99" in text


def test_non_canonical_encoding(tmp_path, schemas):
    """The same field twice: it decodes (the last one wins) but is not what a writer makes."""

    def twice(topic, msg):
        if topic == "/hmas/events":
            return msg.SerializeToString() + type(msg)(outcome="refused").SerializeToString()
        return msg

    text = problems(write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=4, hook=twice))
    assert "/hmas/events message 1 (log_time 2000000): the hmas.Event decoded from it does not re-encode to the bytes stored" in text


def test_refused_event_must_have_empty_to(tmp_path, schemas):
    def bad(topic, msg):
        if topic == "/hmas/events":
            msg.to = "line"
        return msg

    text = problems(write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=30, hook=bad))
    assert "tick 15: a refused event has `to` 'line' (expected empty)" in text


def test_event_cause_and_outcome(tmp_path, schemas):
    def bad(topic, msg):
        if topic == "/hmas/events":
            msg.cause, msg.outcome = "timer", "ignored"
        return msg

    text = problems(write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=30, hook=bad))
    assert "tick 15: cause 'timer' is not one of ['external', 'fault', 'guard', 'time']" in text
    assert "tick 15: outcome 'ignored' is not one of ['deferred', 'noted', 'refused', 'taken']" in text


def test_fault_events_are_noted(tmp_path, schemas):
    def bad(topic, msg):
        if topic == "/hmas/events":
            msg.cause = "fault"
        return msg

    text = problems(write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=30, hook=bad))
    assert "tick 15: cause 'fault' with outcome 'refused'" in text
    assert "tick 15: a fault event 'transform1' to ''" in text


def test_wrong_dimension_and_ids(tmp_path, schemas):
    def bad(topic, msg):
        if topic == "/hmas/state" and msg.tick == 3:
            msg.agents[0].x.append(0.0)
            msg.agents[1].id = 7
        return msg

    text = problems(write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=5, hook=bad))
    assert "tick 3: agent ids [1, 7, 3, 4], expected 1..4" in text
    assert "agent 1 x has 3 components, dim is 2" in text


def test_formation_and_coupling_names(tmp_path, schemas):
    def bad(topic, msg):
        if topic == "/hmas/state" and msg.tick == 2:
            msg.formation, msg.coupling = "hexagon", "J9"
        return msg

    text = problems(write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=5, hook=bad))
    assert "tick 2: formation 'hexagon' is not one of the scenario's" in text
    assert "tick 2: coupling 'J9' is not one of the scenario's ['J1', 'J2']" in text


def test_log_time_must_be_t(tmp_path, schemas):
    text = problems(write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=5, log_time_offset=1))
    assert "/hmas/state message 1 (log_time 1) tick 0: log_time 1 != round(t * 1e9) = 0" in text


def test_sequence_numbers_count_from_zero(tmp_path, schemas, monkeypatch):
    from mcap.writer import Writer

    orig = Writer.add_message

    def skip_one(self, channel_id, log_time, data, publish_time, sequence=0):
        orig(self, channel_id, log_time, data, publish_time, sequence + (channel_id == 2 and sequence >= 2))

    monkeypatch.setattr(Writer, "add_message", skip_one)
    out = write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=4)
    monkeypatch.undo()
    text = problems(out)
    assert "/hmas/metrics message 3 (log_time 2000000): sequence 3, expected 2 (each channel numbers its messages from 0)" in text


def test_t_must_be_tick_times_dt(tmp_path, schemas):
    def bad(topic, msg):
        if topic == "/hmas/metrics" and msg.tick == 4:
            msg.tick = 5
        return msg

    text = problems(write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=6, hook=bad))
    assert "t = 0.004 but tick 5 × dt 0.001 = 0.005" in text


def test_ticks_must_increase(tmp_path, schemas):
    def swap(topic, msg):
        if topic == "/hmas/state" and msg.tick == 4:
            msg.tick, msg.t = 2, 0.002
        return msg

    text = problems(write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=6, hook=swap))
    assert "tick 2 does not follow tick 3" in text


def test_clearance_absent_exactly_without_obstacles(tmp_path, schemas):
    def absent(topic, msg):
        if topic == "/hmas/metrics":
            msg.ClearField("min_clearance")
        return msg

    text = problems(write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=3, hook=absent))
    assert "min_clearance is absent but the scenario has 2 obstacle(s)" in text

    # No sentinel: a present 0.0 is a value, and paper-fig1 has no obstacle.
    def sentinel(topic, msg):
        if topic == "/hmas/metrics":
            msg.min_clearance = 0.0
        return msg

    text = problems(write_recording(tmp_path / "y.mcap", FIG1, schemas, ticks=3, hook=sentinel), FIG1)
    assert "min_clearance 0.0 but the scenario has no obstacle (expected absent)" in text


def test_separation_present_with_agents(tmp_path, schemas):
    def absent(topic, msg):
        if topic == "/hmas/metrics" and msg.tick == 1:
            msg.ClearField("min_separation")
        return msg

    text = problems(write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=3, hook=absent))
    assert "tick 1: min_separation is absent with 4 agents" in text


def test_numbers_must_be_finite(tmp_path, schemas):
    def nan(topic, msg):
        if topic == "/hmas/metrics" and msg.tick == 1:
            msg.phi = math.nan
        if topic == "/hmas/state" and msg.tick == 2:
            msg.agents[3].u[1] = math.inf
        return msg

    text = problems(write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=3, hook=nan))
    assert "/hmas/metrics message 2 (log_time 1000000) tick 1: not finite: phi = nan" in text
    assert "/hmas/state message 3 (log_time 2000000) tick 2: not finite: agents[3].u[1] = inf" in text


def test_scene_timestamps_are_log_times(tmp_path, schemas):
    def late(topic, msg):
        if topic == "/foxglove/scene":
            msg.entities[1].timestamp.nanos += 1
        return msg

    text = problems(write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=10, hook=late))
    assert "/foxglove/scene message 1 (log_time 0): entities[1] ('agent/2') timestamp 1 ns != log_time" in text


# --- attachment and metadata ---------------------------------------------------------------


def test_attachment_must_be_the_scenario(tmp_path, schemas):
    out = write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=3, attachment=FIG3.read_bytes() + b"\n")
    assert "attachment 'scenario.toml'" in problems(out)


def _metadata(**changes) -> dict[str, str]:
    raw = FIG3.read_bytes()
    meta = {
        "version": "1",
        "encoding": "protobuf",
        "name": "paper-fig3",
        "scenario_sha256": hashlib.sha256(raw).hexdigest(),
        "scenario": raw.decode(),
        "record_every": "1",
        "scene_hz": "50",
    }
    meta.update(changes)
    return {k: v for k, v in meta.items() if v is not None}


def test_metadata(tmp_path, schemas):
    def text(**changes) -> str:
        out = write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=3, metadata=_metadata(**changes))
        return problems(out)

    check_recording(write_recording(tmp_path / "ok.mcap", FIG3, schemas, ticks=3, metadata=_metadata()), FIG3)
    assert "metadata scenario_sha256 " + "0" * 64 in text(scenario_sha256="0" * 64)
    assert "metadata 'hmas' has no 'version'" in text(version=None)
    assert "metadata key 'scenario' differs from the scenario file" in text(scenario=FIG3.read_text() + "#")
    assert "metadata encoding 'json', expected 'protobuf'" in text(encoding="json")
    assert "metadata name 'fig3' is not the scenario's name 'paper-fig3'" in text(name="fig3")
    assert "metadata record_every '0' is not a whole number from 1" in text(record_every="0")
    assert "metadata scene_hz 'fast' is not a positive number" in text(scene_hz="fast")


def test_closing_record(tmp_path, schemas):
    ok = write_recording(tmp_path / "ok.mcap", FIG3, schemas, ticks=30)
    report = check_recording(ok, FIG3, expect_complete=True)
    run = report.run_metadata
    assert run["last_tick"] == "30" and run["t_end"] == "0.03" and run["events_taken"] == ""
    assert json.loads(run["final_metrics"]) == report.last_metrics

    def text(**changes) -> str:
        out = write_recording(tmp_path / "x.mcap", FIG3, schemas, ticks=30, closing=run | changes)
        return problems(out)

    assert "metadata 'hmas.run': last_tick '29', the last state is of tick 30" in text(last_tick="29")
    assert "metadata 'hmas.run': t_end '0.029', the last state is at t = 0.03" in text(t_end="0.029")
    assert "metadata 'hmas.run': final_metrics {} is not the last metrics message" in text(final_metrics="{}")
    assert "metadata 'hmas.run': events_taken 'form at tick 1 (a -> b)', the events give ''" in text(
        events_taken="form at tick 1 (a -> b)"
    )
    # A file without one (a killed writer's, before `hmas recover`) is incomplete, not wrong.
    none = write_recording(tmp_path / "none.mcap", FIG3, schemas, ticks=30, closing=False)
    check_recording(none, FIG3)
    assert "no closing metadata record 'hmas.run'" in problems(none, expect_complete=True)
