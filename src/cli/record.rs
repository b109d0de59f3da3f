//! MCAP recording of the control loop: every tick's inputs and outputs, the G-code sent, log
//! lines, in an MCAP file that Foxglove opens with no set-up (JSON messages with JSON schemas;
//! the log on Foxglove's `foxglove.Log` schema). Channels: `docs/rehearsal.md`.
//!
//! Chunked and flushed after every tick, so a file cut off by a crash holds every tick up to
//! the last flush (readable by a streaming reader); a normal end, SIGINT included, writes the
//! summary and footer.

use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};

use anyhow::Context;
use mcap::records::MessageHeader;
use serde_json::{Value, json};

/// Foxglove's `foxglove.Log` as a JSON schema.
const LOG_SCHEMA: &str = r#"{"title":"foxglove.Log","type":"object","properties":{"timestamp":{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}},"level":{"type":"integer","description":"0 unknown, 1 debug, 2 info, 3 warning, 4 error, 5 fatal"},"message":{"type":"string"},"name":{"type":"string"},"file":{"type":"string"},"line":{"type":"integer","minimum":0}}}"#;

/// The parts of Foxglove's JSON schemas the recording uses (`foxglove/schemas`, jsonschema
/// folder): Foxglove picks the panel by the schema's name; the properties document the fields.
const TIME: &str = r#"{"type":"object","properties":{"sec":{"type":"integer","minimum":0},"nsec":{"type":"integer","minimum":0,"maximum":999999999}}}"#;
const COLOR: &str = r#"{"type":"object","properties":{"r":{"type":"number"},"g":{"type":"number"},"b":{"type":"number"},"a":{"type":"number"}}}"#;

fn image_annotations_schema() -> String {
    format!(
        r#"{{"title":"foxglove.ImageAnnotations","type":"object","properties":{{"circles":{{"type":"array","items":{{"type":"object","properties":{{"timestamp":{TIME},"position":{{"type":"object","properties":{{"x":{{"type":"number"}},"y":{{"type":"number"}}}}}},"diameter":{{"type":"number"}},"thickness":{{"type":"number"}},"fill_color":{COLOR},"outline_color":{COLOR}}}}}}},"points":{{"type":"array","items":{{"type":"object","properties":{{"timestamp":{TIME},"type":{{"type":"integer","description":"0 unknown, 1 points, 2 line loop, 3 line strip, 4 line list"}},"points":{{"type":"array","items":{{"type":"object","properties":{{"x":{{"type":"number"}},"y":{{"type":"number"}}}}}}}},"outline_color":{COLOR},"outline_colors":{{"type":"array","items":{COLOR}}},"fill_color":{COLOR},"thickness":{{"type":"number"}}}}}}}},"texts":{{"type":"array","items":{{"type":"object"}}}}}}}}"#
    )
}

fn scene_update_schema() -> String {
    let vec3 = r#"{"type":"object","properties":{"x":{"type":"number"},"y":{"type":"number"},"z":{"type":"number"}}}"#;
    format!(
        r#"{{"title":"foxglove.SceneUpdate","type":"object","properties":{{"deletions":{{"type":"array","items":{{"type":"object"}}}},"entities":{{"type":"array","items":{{"type":"object","properties":{{"timestamp":{TIME},"frame_id":{{"type":"string"}},"id":{{"type":"string"}},"lifetime":{TIME},"frame_locked":{{"type":"boolean"}},"metadata":{{"type":"array","items":{{"type":"object","properties":{{"key":{{"type":"string"}},"value":{{"type":"string"}}}}}}}},"lines":{{"type":"array","items":{{"type":"object","properties":{{"type":{{"type":"integer","description":"0 line strip, 1 line loop, 2 line list"}},"pose":{{"type":"object","properties":{{"position":{vec3},"orientation":{{"type":"object","properties":{{"x":{{"type":"number"}},"y":{{"type":"number"}},"z":{{"type":"number"}},"w":{{"type":"number"}}}}}}}}}},"thickness":{{"type":"number"}},"scale_invariant":{{"type":"boolean"}},"points":{{"type":"array","items":{vec3}}},"color":{COLOR},"colors":{{"type":"array","items":{COLOR}}},"indices":{{"type":"array","items":{{"type":"integer"}}}}}}}}}}}}}}}}}}}}"#
    )
}

/// Topics and the titles of their schemas.
pub const TOPICS: [(&str, &str); 9] = [
    ("/config", "hmmarl.RehearsalConfig"),
    ("/tick/input", "hmmarl.TickInput"),
    ("/tick/output", "hmmarl.TickOutput"),
    ("/gcode/sent", "hmmarl.GcodeLine"),
    ("/gcode/reply", "hmmarl.GcodeReply"),
    ("/status", "hmmarl.ControllerStatus"),
    ("/camera/annotations", "foxglove.ImageAnnotations"),
    ("/scene", "foxglove.SceneUpdate"),
    ("/log", "foxglove.Log"),
];

/// Log levels of `foxglove.Log`.
pub const INFO: u8 = 2;
/// Warning.
pub const WARNING: u8 = 3;
/// Error.
pub const ERROR: u8 = 4;

/// An open recording.
pub struct Recorder {
    writer: mcap::Writer<BufWriter<File>>,
    channels: HashMap<&'static str, u16>,
    sequence: u32,
    path: PathBuf,
}

impl Recorder {
    /// Creates `path` (and its folder) and writes the configuration as the first message.
    pub fn create(path: &Path, config: &Value) -> anyhow::Result<Self> {
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("creating the recording folder {}", dir.display()))?;
        }
        let file = File::create(path)
            .with_context(|| format!("creating the recording {}", path.display()))?;
        let mut writer = mcap::WriteOptions::new()
            .compression(None)
            .profile("")
            .library(concat!("hmmarl ", env!("CARGO_PKG_VERSION")))
            .create(BufWriter::new(file))
            .with_context(|| format!("writing {}", path.display()))?;
        let mut channels = HashMap::new();
        for (topic, title) in TOPICS {
            let schema = match title {
                "foxglove.Log" => LOG_SCHEMA.to_owned(),
                "foxglove.ImageAnnotations" => image_annotations_schema(),
                "foxglove.SceneUpdate" => scene_update_schema(),
                _ => json!({"title": title, "type": "object"}).to_string(),
            };
            let sid = writer.add_schema(title, "jsonschema", schema.as_bytes())?;
            let cid = writer.add_channel(sid, topic, "json", &BTreeMap::new())?;
            channels.insert(topic, cid);
        }
        let mut r = Self {
            writer,
            channels,
            sequence: 0,
            path: path.to_owned(),
        };
        r.write("/config", 0, config)?;
        r.flush()?;
        Ok(r)
    }

    /// One message on `topic` at `time_ns` (the loop's clock).
    pub fn write(&mut self, topic: &str, time_ns: u64, value: &Value) -> anyhow::Result<()> {
        let channel_id = *self
            .channels
            .get(topic)
            .with_context(|| format!("no channel {topic}"))?;
        self.sequence += 1;
        let data = serde_json::to_vec(value)?;
        self.writer.write_to_known_channel(
            &MessageHeader {
                channel_id,
                sequence: self.sequence,
                log_time: time_ns,
                publish_time: time_ns,
            },
            &data,
        )?;
        Ok(())
    }

    /// A `foxglove.Log` line.
    pub fn log(&mut self, time_ns: u64, level: u8, message: &str) -> anyhow::Result<()> {
        let v = json!({
            "timestamp": Self::time(time_ns),
            "level": level,
            "message": message,
            "name": "hmmarl",
            "file": "",
            "line": 0,
        });
        self.write("/log", time_ns, &v)
    }

    /// Foxglove time of a loop time, ns.
    pub fn time(time_ns: u64) -> Value {
        json!({"sec": time_ns / 1_000_000_000, "nsec": time_ns % 1_000_000_000})
    }

    /// Ends the current chunk and flushes it to the file.
    pub fn flush(&mut self) -> anyhow::Result<()> {
        self.writer.flush()?;
        Ok(())
    }

    /// Writes the summary and the footer.
    pub fn finish(mut self) -> anyhow::Result<PathBuf> {
        self.writer
            .finish()
            .with_context(|| format!("finishing {}", self.path.display()))?;
        Ok(self.path)
    }
}

/// A recording's messages.
pub struct Messages {
    /// (topic, log time, JSON), in order.
    pub messages: Vec<(String, u64, Value)>,
    /// Why reading stopped before the end, for a file cut off (a crash): the messages before
    /// the damage are kept.
    pub cut_off: Option<String>,
}

/// The messages of a recording, in order, up to the end or to the first damaged record.
pub fn read(path: &Path) -> anyhow::Result<Messages> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    read_bytes(&bytes, &path.display().to_string())
}

/// [`read`] on the file's bytes; `name` for messages.
pub fn read_bytes(bytes: &[u8], name: &str) -> anyhow::Result<Messages> {
    lengths::check(bytes).map_err(|e| anyhow::anyhow!("{name}: not an MCAP recording ({e})"))?;
    let mut out = Vec::new();
    let mut cut_off = None;
    for m in mcap::MessageStream::new(bytes).with_context(|| format!("{name}: not an MCAP file"))? {
        let m = match m {
            Ok(m) => m,
            Err(e) => {
                cut_off = Some(e.to_string());
                break;
            }
        };
        let v: Value = serde_json::from_slice(&m.data).with_context(|| {
            format!(
                "{name}: message {} on {} is not JSON",
                m.sequence, m.channel.topic
            )
        })?;
        out.push((m.channel.topic.clone(), m.log_time, v));
    }
    Ok(Messages {
        messages: out,
        cut_off,
    })
}

/// A small finished recording (configuration, two ticks, a log line), as bytes: the fuzz
/// harness's seed.
pub fn example_bytes() -> anyhow::Result<Vec<u8>> {
    let dir = std::env::temp_dir().join(format!("hmmarl-example-{}", std::process::id()));
    let path = dir.join("example.mcap");
    let mut r = Recorder::create(
        &path,
        &json!({"format": "hmmarl-recording/1", "task": "A12L"}),
    )?;
    for k in 0..2u64 {
        let t = 1_000_000_000 + k * 133_333_333;
        r.write(
            "/tick/input",
            t,
            &json!({"now_ns": t, "frame": {"capture_time_ns": t, "sequence": k + 1,
                    "new_publisher": k == 0, "valid": true,
                    "points_px": [[1.0, 2.0], [1.5, 2.5], [2.0, 3.0]]},
                    "commands": ["Select(0)", "Start"], "position": [0.0, 0.0, 0.0, 0.0],
                    "dt_s": 0.13333333333333333, "nan_injected": false,
                    "events_before": [], "events_after": []}),
        )?;
        r.write("/tick/output", t, &json!({"state": "Running(0)"}))?;
    }
    r.log(1_300_000_000, INFO, "end")?;
    r.finish()?;
    let bytes = std::fs::read(&path)?;
    let _ = std::fs::remove_dir_all(&dir);
    Ok(bytes)
}

/// A check of every length prefix in an MCAP file against the record that holds it (MCAP
/// specification, records of version 0), before the `mcap` crate reads it: mcap 0.26 reserves a
/// string's declared length before reading it, so one corrupt length in a small file asks for
/// up to 4 GiB and the process aborts (found by libFuzzer on `hmmarl replay`'s reader). Only
/// lengths are checked; everything else is left to the reader. Unknown opcodes are skipped.
mod lengths {
    const MAGIC: &[u8] = b"\x89MCAP0\r\n";
    /// The largest record a file cut off inside it may declare (1 GiB).
    const MAX_RECORD: u64 = 1 << 30;

    /// Reads a record's fields in order; every failure is a field running past the record.
    struct Fields<'a>(&'a [u8], u8);

    impl<'a> Fields<'a> {
        fn take(&mut self, n: u64, what: &str) -> Result<&'a [u8], String> {
            let n = usize::try_from(n)
                .ok()
                .filter(|&n| n <= self.0.len())
                .ok_or_else(|| {
                    format!(
                        "record 0x{:02x}: {what} of {n} bytes in {} remaining",
                        self.1,
                        self.0.len()
                    )
                })?;
            let (head, rest) = self.0.split_at(n);
            self.0 = rest;
            Ok(head)
        }
        fn skip(&mut self, n: u64) -> Result<(), String> {
            self.take(n, "fixed fields").map(|_| ())
        }
        fn u32(&mut self) -> Result<u32, String> {
            let b = self.take(4, "a length")?;
            Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        }
        fn u64(&mut self) -> Result<u64, String> {
            let b = self.take(8, "a length")?;
            Ok(u64::from_le_bytes(b.try_into().expect("8 bytes")))
        }
        /// A string or a byte array with a u32 length.
        fn prefixed32(&mut self) -> Result<&'a [u8], String> {
            let n = self.u32()?;
            self.take(u64::from(n), "a string")
        }
        /// A map of strings to strings (u32 byte length, then the pairs).
        fn string_map(&mut self) -> Result<(), String> {
            let mut map = Fields(self.prefixed32()?, self.1);
            while !map.0.is_empty() {
                map.prefixed32()?;
                map.prefixed32()?;
            }
            Ok(())
        }
    }

    /// Checks the records of a file (with its magic).
    pub fn check(bytes: &[u8]) -> Result<(), String> {
        let body = bytes.strip_prefix(MAGIC).ok_or("no MCAP magic")?;
        records(body)
    }

    /// The records of the data section. A record running past the end is a file cut off by a
    /// crash, which the reader reports, keeping what came before; but the reader parses a
    /// chunk's records as they come, so the part of a cut-off chunk that is there is checked
    /// too.
    fn records(mut b: &[u8]) -> Result<(), String> {
        while b.len() >= 9 && !b.starts_with(MAGIC) {
            let op = b[0];
            let len = u64::from_le_bytes(b[1..9].try_into().expect("8 bytes"));
            let rest = &b[9..];
            match usize::try_from(len).ok().filter(|&n| n <= rest.len()) {
                Some(n) => {
                    let (body, after) = rest.split_at(n);
                    b = after;
                    record(Fields(body, op), false)?;
                }
                // A cut-off record; but one declared larger than any recording writes (its
                // chunks are one tick each) is corrupt: mcap 0.26 overflows on 2^64 - 1.
                None if len > MAX_RECORD => {
                    return Err(format!("record 0x{op:02x} of {len} bytes"));
                }
                None => return record(Fields(rest, op), true),
            }
        }
        // Fewer than 9 bytes left: a file cut off inside a record header.
        Ok(())
    }

    /// The records of a chunk: `n` bytes declared, of which `present` are in the file (fewer
    /// when the file was cut off inside the chunk).
    fn chunk_records(present: &[u8], n: u64) -> Result<(), String> {
        let mut b = present;
        let mut left = n;
        while !b.is_empty() {
            if b.len() < 9 {
                return if left > b.len() as u64 {
                    Ok(())
                } else {
                    Err(format!("{} stray bytes at the end of a chunk", b.len()))
                };
            }
            let op = b[0];
            let len = u64::from_le_bytes(b[1..9].try_into().expect("8 bytes"));
            if left < 9 {
                return Err(format!(
                    "a record header past the chunk's declared end ({left} bytes left)"
                ));
            }
            let room = left - 9;
            if len > room {
                return Err(format!(
                    "record 0x{op:02x} of {len} bytes in a chunk of {room} remaining"
                ));
            }
            let rest = &b[9..];
            let Some(body_len) = usize::try_from(len).ok().filter(|&l| l <= rest.len()) else {
                // Cut off inside this record: the reader stops here.
                return Ok(());
            };
            let (body, after) = rest.split_at(body_len);
            record(Fields(body, op), false)?;
            b = after;
            left -= 9 + len;
        }
        Ok(())
    }

    /// One record's length prefixes; `cut_off`: the record's end is missing from the file (only
    /// a chunk's present part is checked then).
    fn record(mut f: Fields<'_>, cut_off: bool) -> Result<(), String> {
        if cut_off && f.1 != 0x06 {
            return Ok(());
        }
        match f.1 {
            // Header: profile, library.
            0x01 => {
                f.prefixed32()?;
                f.prefixed32()?;
            }
            // Schema: id, name, encoding, data.
            0x03 => {
                f.skip(2)?;
                f.prefixed32()?;
                f.prefixed32()?;
                f.prefixed32()?;
            }
            // Channel: id, schema id, topic, message encoding, metadata.
            0x04 => {
                f.skip(4)?;
                f.prefixed32()?;
                f.prefixed32()?;
                f.string_map()?;
            }
            // Chunk: times, uncompressed size and crc, compression, records. A cut-off file may
            // end inside the header: nothing of the chunk is read then.
            0x06 => {
                let header = (|| -> Result<_, String> {
                    f.skip(28)?;
                    let compression = f.prefixed32()?.to_vec();
                    Ok((compression, f.u64()?))
                })();
                let (compression, n) = match header {
                    Ok(h) => h,
                    Err(_) if cut_off => return Ok(()),
                    Err(e) => return Err(e),
                };
                if cut_off {
                    if compression.is_empty() {
                        chunk_records(f.0, n)?;
                    }
                } else {
                    let inner = f.take(n, "the chunk's records")?;
                    if compression.is_empty() {
                        chunk_records(inner, n)?;
                    }
                }
            }
            // Message index: channel id, (time, offset) pairs.
            0x07 => {
                f.skip(2)?;
                f.prefixed32()?;
            }
            // Chunk index: times, offset, length, offsets map, index length, compression, sizes.
            0x08 => {
                f.skip(32)?;
                f.prefixed32()?;
                f.skip(8)?;
                f.prefixed32()?;
            }
            // Attachment: times, name, media type, data.
            0x09 => {
                f.skip(16)?;
                f.prefixed32()?;
                f.prefixed32()?;
                let n = f.u64()?;
                f.take(n, "the attachment")?;
            }
            // Attachment index: offsets, times, size, name, media type.
            0x0A => {
                f.skip(40)?;
                f.prefixed32()?;
                f.prefixed32()?;
            }
            // Statistics: message count u64, schema count u16, channel, attachment, metadata
            // and chunk counts u32, start and end times u64; channel message counts.
            0x0B => {
                f.skip(42)?;
                f.prefixed32()?;
            }
            // Metadata: name, map.
            0x0C => {
                f.prefixed32()?;
                f.string_map()?;
            }
            // Metadata index: offset, length, name.
            0x0D => {
                f.skip(16)?;
                f.prefixed32()?;
            }
            _ => {}
        }
        Ok(())
    }
}
