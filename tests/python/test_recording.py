"""The control loop's MCAP recording, read back by the `mcap` package (an independent reader):
its channels, schemas and message counts, and the ticks of an injected fault.

`hmmarl rehearse` writes the recording (`docs/rehearsal.md`, "Recording"); the binary is the one
`make test`'s Rust tests built (target/debug), built here if it is missing.
"""

from __future__ import annotations

import json
import re
import subprocess
from pathlib import Path

from mcap.reader import make_reader

REPO = Path(__file__).resolve().parents[2]
TOPICS = {
    "/config",
    "/tick/input",
    "/tick/output",
    "/gcode/sent",
    "/gcode/reply",
    "/status",
    "/camera/annotations",
    "/scene",
    "/log",
}
FOXGLOVE = {
    "/log": "foxglove.Log",
    "/camera/annotations": "foxglove.ImageAnnotations",
    "/scene": "foxglove.SceneUpdate",
}


def hmmarl() -> Path:
    for profile in ("debug", "release"):
        path = REPO / "target" / profile / "hmmarl"
        if path.is_file():
            return path
    subprocess.run(["cargo", "build", "--quiet", "--bin", "hmmarl"], cwd=REPO, check=True)
    return REPO / "target" / "debug" / "hmmarl"


def test_a_recording_reads_back_with_the_mcap_package(tmp_path: Path) -> None:
    path = tmp_path / "r.mcap"
    run = subprocess.run(
        [hmmarl(), "rehearse", "--fast", "--quiet", "--max-steps", "80"]
        + ["--fault", "nan@40", "--record", str(path)],
        cwd=REPO,
        capture_output=True,
        text=True,
        check=False,
    )
    assert run.returncode == 0, run.stdout + run.stderr
    sent = int(re.search(r"G-code: (\d+) G1 lines sent", run.stdout).group(1))

    with path.open("rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None, "a finished recording has a summary section"
        channels = {c.topic: c for c in summary.channels.values()}
        assert set(channels) == TOPICS
        for c in channels.values():
            assert c.message_encoding == "json"
            assert summary.schemas[c.schema_id].encoding == "jsonschema"
        for topic, name in FOXGLOVE.items():
            schema = summary.schemas[channels[topic].schema_id]
            assert schema.name == name
            assert json.loads(schema.data)["title"] == name
        log_schema = summary.schemas[channels["/log"].schema_id]
        assert "timestamp" in json.loads(log_schema.data)["properties"]
        counts = summary.statistics.channel_message_counts
        count = {topic: counts.get(c.id, 0) for topic, c in channels.items()}
        # NaN at period 40: that tick holds and faults, the next quick-stops: 42 ticks.
        assert count["/config"] == 1
        assert count["/tick/input"] == count["/tick/output"] == 42
        assert count["/gcode/sent"] == sent
        # Over the bench link every tick publishes a status and the 3-D truth; every frame
        # (none dropped here) is annotated; the board answers each line with an ok.
        assert count["/status"] == count["/scene"] == count["/camera/annotations"] == 42
        assert count["/gcode/reply"] >= sent
        assert count["/log"] >= 2

        config = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/config"])]
        assert config[0]["format"] == "hmmarl-recording/1"
        assert (config[0]["task"], config[0]["anatomy"]) == ("A12L", "phantom")

        outputs = [
            (m.log_time, json.loads(m.data))
            for _, _, m in reader.iter_messages(topics=["/tick/output"])
        ]
        times = [t for t, _ in outputs]
        assert times == sorted(times) and len(set(times)) == len(times)
        assert all(o["state"] == "Running(0)" for _, o in outputs[:40])
        assert outputs[40][1]["state"] == "Faulted(BadAction)"
        assert outputs[40][1]["commanded"].startswith("Hold(BadAction(NotFinite")
        assert outputs[41][1]["commanded"] == "QuickStop"
        assert len(outputs[0][1]["observation"]) == 18

        inputs = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/tick/input"])]
        assert inputs[0]["commands"] == ["Select(0)", "Start"]
        assert [i["nan_injected"] for i in inputs].index(True) == 40
        assert len(inputs[5]["frame"]["points_px"]) == 3

        status = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/status"])]
        assert all(st["mode"] == "Navigating" and not st["safe_state"] for st in status[:40])
        assert status[0]["active_agent"] in {"A1", "A2L"}
        assert status[40]["mode"] == "Aborted" and status[40]["safe_state"]

        scenes = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/scene"])]
        assert [e["id"] for e in scenes[0]["entities"]] == ["devices", "vessel-tree"]
        assert [e["id"] for e in scenes[1]["entities"]] == ["devices"]
        wire, catheter = scenes[5]["entities"][0]["lines"]
        assert len(wire["points"]) > 10 and set(wire["points"][0]) == {"x", "y", "z"}

        notes = [
            json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/camera/annotations"])
        ]
        assert len(notes[3]["points"][0]["points"]) == 3
        assert notes[3]["circles"][0]["position"] == notes[3]["points"][0]["points"][0]

        replies = [
            json.loads(m.data)["line"] for _, _, m in reader.iter_messages(topics=["/gcode/reply"])
        ]
        assert any(r.startswith("FIRMWARE_NAME:") for r in replies)
        assert sum(r.startswith("ok") for r in replies) >= sent

        logs = [json.loads(m.data) for _, _, m in reader.iter_messages(topics=["/log"])]
        assert any(entry["level"] == 3 and "quick stop" in entry["message"] for entry in logs)

    # The recording replays bit for bit.
    replay = subprocess.run(
        [hmmarl(), "replay", str(path)], cwd=REPO, capture_output=True, text=True, check=False
    )
    assert replay.returncode == 0, replay.stderr
    assert "replayed 42 ticks" in replay.stdout
