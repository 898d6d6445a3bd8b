//! TensorBoard event files, written directly: `tensorboard --logdir runs/` shows a run's
//! scalars live, with no TensorFlow or Python in the training processes.
//!
//! An event file is a sequence of TFRecords (`u64` length, masked CRC-32C of the length, the
//! bytes, masked CRC-32C of the bytes), each holding one `tensorflow.Event` protobuf: the
//! first carries `file_version = "brain.Event:2"`, every other a `Summary` of scalar values
//! (`Summary.Value { tag, simple_value }`) at a step (here: env steps).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// CRC-32C (Castagnoli), the checksum TFRecord uses.
pub fn crc32c(bytes: &[u8]) -> u32 {
    const TABLE: [u32; 256] = {
        let mut t = [0u32; 256];
        let mut i = 0;
        while i < 256 {
            let mut c = i as u32;
            let mut k = 0;
            while k < 8 {
                c = if c & 1 != 0 { 0x82F6_3B78 ^ (c >> 1) } else { c >> 1 };
                k += 1;
            }
            t[i] = c;
            i += 1;
        }
        t
    };
    let mut c = !0u32;
    for &b in bytes {
        c = TABLE[((c ^ b as u32) & 0xff) as usize] ^ (c >> 8);
    }
    !c
}

fn masked_crc(bytes: &[u8]) -> u32 {
    let c = crc32c(bytes);
    c.rotate_right(15).wrapping_add(0xa282_ead8)
}

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

/// A length-delimited protobuf field.
fn bytes_field(out: &mut Vec<u8>, field: u32, b: &[u8]) {
    varint(out, ((field << 3) | 2) as u64);
    varint(out, b.len() as u64);
    out.extend_from_slice(b);
}

/// The `Event` header: wall_time (field 1, double) and step (field 2, int64).
fn event_head(wall_time: f64, step: i64) -> Vec<u8> {
    let mut e = Vec::with_capacity(64);
    e.push(0x09);
    e.extend_from_slice(&wall_time.to_le_bytes());
    e.push(0x10);
    varint(&mut e, step as u64);
    e
}

/// Appends events to one file in a run's TensorBoard directory.
pub struct EventWriter {
    out: BufWriter<File>,
    path: PathBuf,
    scratch: Vec<u8>,
}

impl EventWriter {
    /// A new event file in `dir` (created if missing). Its name carries the time and the
    /// process id, so a resumed run adds a file beside the earlier ones and TensorBoard reads
    /// them as one run.
    pub fn create(dir: &Path) -> std::io::Result<Self> {
        std::fs::create_dir_all(dir)?;
        let now =
            std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
        let path = dir.join(format!(
            "events.out.tfevents.{}.bodyguard.{}",
            now.as_secs(),
            std::process::id()
        ));
        let mut w = Self {
            out: BufWriter::new(File::create(&path)?),
            path,
            scratch: Vec::with_capacity(1024),
        };
        let mut e = event_head(now.as_secs_f64(), 0);
        bytes_field(&mut e, 3, b"brain.Event:2");
        w.record(&e)?;
        w.out.flush()?;
        Ok(w)
    }

    /// The file written to.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn record(&mut self, data: &[u8]) -> std::io::Result<()> {
        let len = (data.len() as u64).to_le_bytes();
        self.out.write_all(&len)?;
        self.out.write_all(&masked_crc(&len).to_le_bytes())?;
        self.out.write_all(data)?;
        self.out.write_all(&masked_crc(data).to_le_bytes())
    }

    /// One event holding `scalars` (tag, value) at `step`, flushed so a live TensorBoard sees
    /// it. Non-finite values are written as they are (TensorBoard shows them as gaps).
    pub fn scalars<'a>(
        &mut self,
        step: u64,
        scalars: impl IntoIterator<Item = (&'a str, f32)>,
    ) -> std::io::Result<()> {
        let wall = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .unwrap_or_default()
            .as_secs_f64();
        self.scratch.clear();
        let mut value = Vec::with_capacity(64);
        for (tag, v) in scalars {
            value.clear();
            bytes_field(&mut value, 1, tag.as_bytes());
            value.push(0x15); // simple_value: field 2, fixed32
            value.extend_from_slice(&v.to_le_bytes());
            bytes_field(&mut self.scratch, 1, &value);
        }
        let mut e = event_head(wall, step as i64);
        bytes_field(&mut e, 5, &self.scratch);
        self.record(&e)?;
        self.out.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn crc32c_matches_the_standard_check_value() {
        // The CRC-32C catalogue's check value for "123456789".
        assert_eq!(crc32c(b"123456789"), 0xE306_9283);
        assert_eq!(crc32c(b""), 0);
    }

    #[test]
    fn varints_encode_as_protobuf_does() {
        let enc = |v| {
            let mut o = Vec::new();
            varint(&mut o, v);
            o
        };
        assert_eq!(enc(1), vec![1]);
        assert_eq!(enc(300), vec![0xac, 0x02]);
        assert_eq!(enc(u64::MAX).len(), 10);
    }

    /// Read back the records of a file, checking both checksums of each.
    fn records(path: &Path) -> Vec<Vec<u8>> {
        let b = std::fs::read(path).unwrap();
        let mut out = Vec::new();
        let mut i = 0;
        while i < b.len() {
            let len_bytes = &b[i..i + 8];
            let len = u64::from_le_bytes(len_bytes.try_into().unwrap()) as usize;
            let crc = u32::from_le_bytes(b[i + 8..i + 12].try_into().unwrap());
            assert_eq!(crc, masked_crc(len_bytes), "length checksum");
            let data = &b[i + 12..i + 12 + len];
            let dcrc = u32::from_le_bytes(b[i + 12 + len..i + 16 + len].try_into().unwrap());
            assert_eq!(dcrc, masked_crc(data), "data checksum");
            out.push(data.to_vec());
            i += 16 + len;
        }
        out
    }

    #[test]
    fn a_file_is_a_version_record_then_one_record_per_call() {
        let tmp = tempfile::tempdir().unwrap();
        let tmp = tmp.path();
        let dir = tmp.join("events");
        let mut w = EventWriter::create(&dir).unwrap();
        w.scalars(1000, [("learner/q_mean", -3.5f32), ("episode/rt/street", 0.25)]).unwrap();
        w.scalars(2000, [("learner/q_mean", -4.0f32)]).unwrap();
        let r = records(w.path());
        assert_eq!(r.len(), 3);
        assert!(r[0].windows(13).any(|s| s == b"brain.Event:2"));
        // Step 1000 as a varint after the step tag (0x10), and both tags and values present.
        assert!(r[1].windows(3).any(|s| s == [0x10, 0xe8, 0x07]));
        assert!(r[1].windows(14).any(|s| s == b"learner/q_mean"));
        assert!(r[1].windows(4).any(|s| s == (-3.5f32).to_le_bytes()));
        assert!(r[1].windows(17).any(|s| s == b"episode/rt/street"));
        assert!(!r[2].windows(17).any(|s| s == b"episode/rt/street"));
    }
}
