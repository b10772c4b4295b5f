//! `psi bench record`: recording throughput per setting, beside a plain sequential write of
//! the same bytes in the same run.

use std::io::Write as _;
use std::path::Path;
use std::time::Instant;

use psi_dataflow::{Message, StreamInfo};
use serde::Serialize;

use crate::RecordError;
use crate::write::{Compression, RecordOptions, Recorder};

/// One setting's figures.
#[derive(Clone, Debug, Serialize)]
pub struct RecordBenchRow {
    pub setting: String,
    pub compression: Compression,
    pub crcs: bool,
    /// Body bytes recorded per second.
    pub mb_per_s: f64,
    /// This setting's throughput over the plain write's.
    pub ratio_to_plain: f64,
    /// Share of one core spent recording a stream of `frames_per_s` frame sets (the writer is
    /// single-threaded, so wall time while writing is its CPU time).
    pub core_share: f64,
    pub file_bytes: u64,
    pub compression_ratio: f64,
}

/// The whole table.
#[derive(Clone, Debug, Serialize)]
pub struct RecordBench {
    pub frames: usize,
    pub bytes: u64,
    pub frames_per_s: f64,
    pub plain_mb_per_s: f64,
    pub rows: Vec<RecordBenchRow>,
}

/// Record `messages` (one "frame set" = `per_frame` consecutive messages) with each setting in
/// `dir`, and write the same bodies plainly; best of `repeats` runs each.
pub fn run(
    messages: &[Message],
    streams: &[StreamInfo],
    per_frame: usize,
    frames_per_s: f64,
    dir: &Path,
    repeats: usize,
) -> Result<RecordBench, RecordError> {
    let bytes: u64 = messages.iter().map(|m| m.body.len() as u64).sum();
    let frames = messages.len() / per_frame.max(1);
    let io = |p: &Path| {
        let p = p.to_path_buf();
        move |e: std::io::Error| RecordError::Io {
            path: p.clone(),
            source: e,
        }
    };
    let plain_path = dir.join("plain.bin");
    let mut plain_s = f64::INFINITY;
    for _ in 0..repeats.max(1) {
        let t = Instant::now();
        let f = std::fs::File::create(&plain_path).map_err(io(&plain_path))?;
        let mut w = std::io::BufWriter::with_capacity(1 << 20, f);
        for m in messages {
            w.write_all(&m.body).map_err(io(&plain_path))?;
        }
        w.flush().map_err(io(&plain_path))?;
        drop(w);
        plain_s = plain_s.min(t.elapsed().as_secs_f64());
    }
    let _ = std::fs::remove_file(&plain_path);
    let plain = bytes as f64 / plain_s;
    let mut rows = Vec::new();
    for (compression, crcs) in [
        (Compression::None, false),
        (Compression::None, true),
        (Compression::Lz4, false),
        (Compression::Lz4, true),
        (Compression::Zstd, false),
        (Compression::Zstd, true),
    ] {
        let options = RecordOptions {
            compression,
            crcs,
            ..RecordOptions::default()
        };
        let path = dir.join(format!("bench-{compression}-{crcs}.mcap"));
        let mut best = f64::INFINITY;
        for _ in 0..repeats.max(1) {
            let t = Instant::now();
            let mut r = Recorder::create(&path, "bench", &options)?;
            for s in streams {
                r.add_stream(s)?;
            }
            for m in messages {
                r.write(m)?;
            }
            r.finish()?;
            best = best.min(t.elapsed().as_secs_f64());
        }
        let file_bytes = std::fs::metadata(&path).map_err(io(&path))?.len();
        let _ = std::fs::remove_file(&path);
        let rate = bytes as f64 / best;
        rows.push(RecordBenchRow {
            setting: format!("{compression}{}", if crcs { " + CRCs" } else { "" }),
            compression,
            crcs,
            mb_per_s: rate / 1e6,
            ratio_to_plain: rate / plain,
            core_share: best / frames.max(1) as f64 * frames_per_s,
            file_bytes,
            compression_ratio: bytes as f64 / file_bytes.max(1) as f64,
        });
    }
    Ok(RecordBench {
        frames,
        bytes,
        frames_per_s,
        plain_mb_per_s: plain / 1e6,
        rows,
    })
}

impl RecordBench {
    pub fn table(&self) -> String {
        let default = RecordOptions::default();
        let mut s = format!(
            "{} frame sets, {:.1} MB; plain sequential write: {:.0} MB/s\n{:<14} {:>9} {:>9} {:>14} {:>10} {:>7}\n",
            self.frames,
            self.bytes as f64 / 1e6,
            self.plain_mb_per_s,
            "setting",
            "MB/s",
            "vs plain",
            format!("core @{:.0} fps", self.frames_per_s),
            "file MB",
            "ratio"
        );
        for r in &self.rows {
            let mark = if r.compression == default.compression && r.crcs == default.crcs {
                " (default)"
            } else {
                ""
            };
            s.push_str(&format!(
                "{:<14} {:>9.0} {:>8.2}× {:>13.1}% {:>10.1} {:>6.2}×{mark}\n",
                r.setting,
                r.mb_per_s,
                r.ratio_to_plain,
                r.core_share * 100.0,
                r.file_bytes as f64 / 1e6,
                r.compression_ratio
            ));
        }
        s
    }
}
