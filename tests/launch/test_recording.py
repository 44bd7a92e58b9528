"""The recording file (`services.record.mcap_file`), its sink and the replay's step lookup."""

from __future__ import annotations

from pathlib import Path

import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from protocol import codec
from protocol import messages as m
from protocol.errors import ConfigError, NotFound
from services.record.mcap_file import RecordingWriter, read_recording
from services.record.replay import select_asks
from services.record.sink import RecordTopic
from tests.protocol.samples import step_record

NS = "rec"
SELECT_KEY = f"torc/{NS}/policy/random/select"
EVENTS_KEY = f"torc/{NS}/planner/events"


def select_request(step: int) -> m.SelectRequest:
    return m.SelectRequest(
        episode_id="e", step=step, target_id=3, target_description="the mug",
        target_visible=False,
        candidates=[m.Candidate(object_id=i, name=f"o{i}", best_score=0.5, n_grasps=2,
                                pixel_count=100) for i in (1, 2)],
        visible_ids=[1, 2], blocked_by=[], seed=7,
    )  # fmt: skip


def episode_records() -> list[m.BusRecord]:
    """A call with a reply, a call with an error reply, a call with none, a publication and
    the last record, with distinct times."""
    request = codec.encode(select_request(0))
    reply = codec.encode(m.SelectReply(object_id=2, policy="random", rationale="uniform"))
    error = codec.encode(m.ErrorReply(code="not_found", message="no", evidence={}, service="x"))
    event = codec.encode(m.StepEvent(episode_id="e", record=step_record(), snapshot_png=b"png"))
    run = codec.encode(m.EpisodeRequest(scene="demo", policy="random", seed=7, max_picks=3,
                                        episode_id="e", record=True))  # fmt: skip

    def rec(seq, kind, key, qt, q, t0, rt="", r=b"", t1=0, last=False) -> m.BusRecord:  # fmt: skip
        return m.BusRecord(episode_id="e", seq=seq, kind=kind, key=key, request_type=qt,
                           request=q, sent_ns=t0, reply_type=rt, reply=r, replied_ns=t1 or t0,
                           last=last)  # fmt: skip

    return [
        rec(0, "call", SELECT_KEY, "torc.SelectRequest", request, 1_000, "torc.SelectReply",
            reply, 2_000),
        rec(1, "call", SELECT_KEY, "torc.SelectRequest", request, 3_000, "torc.ErrorReply",
            error, 4_000),
        rec(2, "call", SELECT_KEY, "torc.SelectRequest", request, 5_000, t1=9_000),
        rec(3, "publication", EVENTS_KEY, "torc.StepEvent", event, 10_000),
        rec(4, "call", f"torc/{NS}/planner/run_episode", "torc.EpisodeRequest", run, 500,
            "torc.EpisodeResult", b"\x80", 11_000, last=True),
    ]  # fmt: skip


def write(path: Path, records: list[m.BusRecord]) -> Path:
    writer = RecordingWriter(path, {"episode_id": "e", "ns": NS, "scene": "demo"})
    for r in records:
        writer.add(r)
    writer.close()
    return path


def test_roundtrip_keeps_keys_types_roles_times_and_bytes(tmp_path):
    """Every request, reply and publication reads back with its key, type name, role,
    time and exact bytes, ordered by time; the metadata and completeness survive."""
    records = episode_records()
    rec = read_recording(write(tmp_path / "e.mcap", records))
    got = [(r.key, r.type_name, r.role, r.time_ns, r.seq, r.payload) for r in rec.messages]
    run = records[4]
    assert got == [
        (run.key, "torc.EpisodeRequest", "request", 500, 4, run.request),
        (SELECT_KEY, "torc.SelectRequest", "request", 1_000, 0, records[0].request),
        (SELECT_KEY, "torc.SelectReply", "reply", 2_000, 0, records[0].reply),
        (SELECT_KEY, "torc.SelectRequest", "request", 3_000, 1, records[1].request),
        (SELECT_KEY, "torc.ErrorReply", "error", 4_000, 1, records[1].reply),
        (SELECT_KEY, "torc.SelectRequest", "request", 5_000, 2, records[2].request),
        (EVENTS_KEY, "torc.StepEvent", "publication", 10_000, 3, records[3].request),
        (run.key, "torc.EpisodeResult", "reply", 11_000, 4, run.reply),
    ]
    assert rec.info == {"format": "1", "episode_id": "e", "ns": NS, "scene": "demo"}
    assert rec.complete and rec.end["records"] == "5"


def test_file_is_plain_mcap_with_msgpack_channels_named_by_key_and_type(tmp_path):
    """A generic MCAP reader sees profile torc, schemas named by torc type, topics = keys,
    message encoding msgpack."""
    with write(tmp_path / "e.mcap", episode_records()).open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert reader.get_header().profile == "torc"
    assert summary is not None
    schemas = {s.name for s in summary.schemas.values()}
    assert schemas == {"torc.SelectRequest", "torc.SelectReply", "torc.ErrorReply",
                       "torc.StepEvent", "torc.EpisodeRequest", "torc.EpisodeResult"}  # fmt: skip
    assert {c.topic for c in summary.channels.values()} == {
        SELECT_KEY,
        EVENTS_KEY,
        f"torc/{NS}/planner/run_episode",
    }
    assert {c.message_encoding for c in summary.channels.values()} == {"msgpack"}
    assert summary.statistics is not None and summary.statistics.message_count == 8


def test_a_recording_without_its_last_record_reads_as_incomplete(tmp_path):
    """A file closed before the episode's last record came says it is not complete."""
    rec = read_recording(write(tmp_path / "e.mcap", episode_records()[:4]))
    assert not rec.complete and len(rec.messages) == 6


def test_truncated_foreign_and_missing_files_are_refused_with_what_is_wrong(tmp_path):
    """A cut file says truncated, a non-MCAP file says so, an MCAP file of another
    profile is not a torc recording, a missing file is named."""
    data = write(tmp_path / "e.mcap", episode_records()).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ConfigError, match="truncated"):
        read_recording(cut)
    text = tmp_path / "notes.mcap"
    text.write_text("hello, not a recording\n")
    with pytest.raises(ConfigError, match=r"not an MCAP file .*not a torc recording"):
        read_recording(text)
    other = tmp_path / "ros.mcap"
    with other.open("wb") as f:
        writer = Writer(f)
        writer.start(profile="ros2", library="someone else")
        writer.finish()
    with pytest.raises(ConfigError, match="not a torc recording"):
        read_recording(other)
    with pytest.raises(ConfigError, match="no recording at"):
        read_recording(tmp_path / "none.mcap")


class FakeBus:
    """Test double of the bus's subscribe: keeps the callbacks to call them by hand."""

    def __init__(self) -> None:
        self.callbacks: dict[str, object] = {}

    def subscribe(self, key, msg_type, callback) -> None:
        self.callbacks[key] = callback


def test_record_topic_writes_only_its_episode_and_counts_lost_records(tmp_path):
    """Records of other episodes are dropped; a gap in the sequence is reported; the last
    record makes the file complete."""
    bus = FakeBus()
    topic = RecordTopic(bus, [NS])
    on_record = bus.callbacks[f"torc/{NS}/planner/record"]
    records = episode_records()
    with topic.recording("e", tmp_path / "e.mcap", {"episode_id": "e"}) as file:
        for r in [records[0], records[2], records[3], records[4]]:  # records[1] is lost
            on_record(r)  # type: ignore[operator]
            on_record(m.BusRecord(**{**r.__dict__, "episode_id": "other"}))  # type: ignore[operator]
        assert file.wait_last(5.0)
    written = file.close()
    assert (written.records, written.complete, written.lost) == (4, True, (1,))
    assert len(read_recording(written.path).messages) == 6


def test_replay_finds_a_steps_choice_or_names_the_steps_that_have_one(tmp_path):
    """The select request of a step comes with its recorded reply (error replies and calls
    without a reply left out); a step without a choice is a NotFound naming the others."""
    rec = read_recording(write(tmp_path / "e.mcap", episode_records()))
    [(request, reply)] = select_asks(rec, 0)
    assert request == select_request(0) and reply.object_id == 2
    with pytest.raises(NotFound, match=r"step 4 made no policy choice .* choice: 0;"):
        select_asks(rec, 4)
