//! Decoding the frames of LeRobot video features with the system `ffmpeg` and `ffprobe`.
//!
//! LeRobot (`dataset_reader.py::_query_videos`, `video_utils.py::decode_video_frames`) asks its
//! decoder (torchcodec, else PyAV) for the frames at `from_timestamp + timestamp` of each row,
//! takes the decoded frame nearest to each query and fails when it is `tolerance_s` (1e-4 s) or
//! more away. This module does the same with one `ffmpeg` call per episode span:
//!
//! ```text
//! ffmpeg [-c:v libdav1d] -noaccurate_seek -ss START -copyts -i FILE -an
//!        -vf trim=end=END,showinfo -fps_mode passthrough -f rawvideo -pix_fmt rgb24 pipe:1
//! ```
//!
//! - `-ss START` before the input with `-noaccurate_seek` seeks to the last keyframe at or before
//!   `START` (a little before the first query) and keeps every frame from there, decoded from
//!   that keyframe, so every frame is exact (no frame is decoded without its references).
//! - `-copyts` keeps the stream's own timestamps, which `showinfo` prints per output frame as
//!   an integer `pts` in the stream time base it reports (`config in time_base: 1/10240`), so
//!   frame times are exact rationals, not ffmpeg's rounded `pts_time`.
//! - `trim=end=END` stops after the frames past the last query; `-fps_mode passthrough` neither
//!   drops nor duplicates frames, so the raw RGB frames on stdout pair one to one with the
//!   `showinfo` lines on stderr.
//! - AV1 is decoded with `libdav1d` (the decoder torchcodec and PyAV pick through FFmpeg's
//!   preference order); other codecs with FFmpeg's default decoder, if `ffmpeg -decoders` lists
//!   one. The RGB conversion is swscale's, as in torchcodec (same libswscale when both use the
//!   system FFmpeg).
//!
//! The decoded span is held in memory (frames from the keyframe before the first query to
//! the one after the last), i.e. about one episode of frames.

use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Mutex, OnceLock};

use super::error::{DatasetError, Result};
use super::image::RgbImage;

/// LeRobot's default `tolerance_s`: the largest allowed distance between a query time and
/// the decoded frame chosen for it (a distance of exactly this much fails, as in LeRobot).
pub const TOLERANCE_S: f64 = 1e-4;

/// What `ffprobe` says about the first video stream of a file.
#[derive(Debug, Clone)]
struct Probe {
    codec: String,
    width: u32,
    height: u32,
}

/// The video decoders of the installed `ffmpeg`: (decoder name, codec it decodes).
fn decoders() -> Result<&'static [(String, String)]> {
    static DECODERS: OnceLock<std::result::Result<Vec<(String, String)>, String>> = OnceLock::new();
    let listed = DECODERS.get_or_init(|| {
        let output = Command::new("ffmpeg")
            .args(["-hide_banner", "-decoders"])
            .stdin(Stdio::null())
            .output()
            .map_err(|e| e.to_string())?;
        let text = String::from_utf8_lossy(&output.stdout);
        let rows = text
            .lines()
            .skip_while(|l| !l.trim_start().starts_with("------"))
            .skip(1)
            .filter_map(|line| {
                let mut words = line.split_whitespace();
                let flags = words.next()?;
                let name = words.next()?;
                if !flags.starts_with('V') {
                    return None;
                }
                let codec = line
                    .rsplit_once("(codec ")
                    .and_then(|(_, rest)| rest.strip_suffix(')'))
                    .unwrap_or(name);
                Some((name.to_string(), codec.to_string()))
            })
            .collect();
        Ok(rows)
    });
    match listed {
        Ok(rows) => Ok(rows),
        Err(reason) => Err(DatasetError::FfmpegMissing {
            program: "ffmpeg",
            reason: reason.clone(),
        }),
    }
}

/// The decoder to ask for explicitly (`libdav1d` for AV1), `None` for FFmpeg's default, or an
/// error when no installed decoder handles `codec`.
fn decoder_for(path: &Path, codec: &str) -> Result<Option<&'static str>> {
    let decoders = decoders()?;
    let has = |name: &str| decoders.iter().any(|(n, _)| n == name);
    if codec == "av1" && has("libdav1d") {
        return Ok(Some("libdav1d"));
    }
    // Hardware-only wrappers (cuvid, qsv, v4l2m2m) do not count as decoders here.
    let software = |(n, c): &&(String, String)| {
        c == codec
            && !["_cuvid", "_qsv", "_v4l2m2m", "_mediacodec", "_rkmpp"]
                .iter()
                .any(|s| n.ends_with(s))
    };
    if decoders.iter().any(|d| software(&d)) {
        return Ok(None);
    }
    Err(DatasetError::UnsupportedCodec {
        path: path.to_path_buf(),
        codec: codec.to_string(),
    })
}

/// Runs `ffprobe` on `path` (cached per file for the life of the process).
fn probe(path: &Path) -> Result<Probe> {
    static CACHE: OnceLock<Mutex<HashMap<PathBuf, Probe>>> = OnceLock::new();
    let cache = CACHE.get_or_init(Default::default);
    if let Some(found) = cache.lock().ok().and_then(|c| c.get(path).cloned()) {
        return Ok(found);
    }
    let output = Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-select_streams",
            "v:0",
            "-show_entries",
            "stream=codec_name,width,height",
            "-of",
            "default=noprint_wrappers=1",
        ])
        .arg(path)
        .stdin(Stdio::null())
        .output()
        .map_err(|e| DatasetError::FfmpegMissing {
            program: "ffprobe",
            reason: e.to_string(),
        })?;
    let failed = |reason: String| DatasetError::VideoDecode {
        path: path.to_path_buf(),
        reason,
    };
    if !output.status.success() {
        return Err(failed(last_line(&output.stderr, "ffprobe failed")));
    }
    let text = String::from_utf8_lossy(&output.stdout);
    let field = |key: &str| {
        text.lines()
            .find_map(|l| l.strip_prefix(key)?.strip_prefix('='))
            .map(str::trim)
    };
    let size = |key: &str| field(key).and_then(|v| v.parse::<u32>().ok());
    let found = match (field("codec_name"), size("width"), size("height")) {
        (Some(codec), Some(width), Some(height)) if width > 0 && height > 0 => Probe {
            codec: codec.to_string(),
            width,
            height,
        },
        _ => return Err(failed("ffprobe found no video stream in it".into())),
    };
    if let Ok(mut c) = cache.lock() {
        c.insert(path.to_path_buf(), found.clone());
    }
    Ok(found)
}

/// The last non-empty line of a program's stderr, or `fallback`.
fn last_line(stderr: &[u8], fallback: &str) -> String {
    String::from_utf8_lossy(stderr)
        .lines()
        .rev()
        .map(str::trim)
        .find(|l| !l.is_empty())
        .unwrap_or(fallback)
        .to_string()
}

/// Frame times (seconds) from `showinfo`'s log: the stream time base of its
/// `config in time_base: N/D` line times the integer `pts:` of each frame line.
fn showinfo_times(stderr: &str) -> Option<Vec<f64>> {
    let mut time_base: Option<(i64, i64)> = None;
    let mut times = Vec::new();
    for line in stderr.lines().filter(|l| l.contains("Parsed_showinfo")) {
        if let Some(rest) = line.split("config in time_base:").nth(1) {
            let base = rest.split(',').next()?.trim();
            let (num, den) = base.split_once('/')?;
            time_base = Some((num.trim().parse().ok()?, den.trim().parse().ok()?));
        } else if line.contains("] n:") {
            let pts: i64 = line
                .split(" pts:")
                .nth(1)?
                .split_whitespace()
                .next()?
                .parse()
                .ok()?;
            let (num, den) = time_base?;
            times.push(pts as f64 * num as f64 / den as f64);
        }
    }
    Some(times)
}

/// Decodes the frames of `path` nearest to each of `times` (seconds in the file's own
/// timeline), LeRobot's way (see the module docs); `fps` sizes the margin after the last query.
pub(crate) fn decode_at(path: &Path, times: &[f64], fps: f64) -> Result<Vec<RgbImage>> {
    if times.is_empty() {
        return Ok(Vec::new());
    }
    let info = probe(path)?;
    let decoder = decoder_for(path, &info.codec)?;
    let first = times.iter().copied().fold(f64::INFINITY, f64::min);
    let last = times.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    let period = 1.0 / fps.max(1e-3);
    let start = (first - 0.5 * period).max(0.0);
    let end = last + 1.5 * period;
    let mut command = Command::new("ffmpeg");
    command.args(["-hide_banner", "-nostdin", "-nostats", "-loglevel", "info"]);
    if let Some(decoder) = decoder {
        command.args(["-c:v", decoder]);
    }
    command
        .args([
            "-noaccurate_seek",
            "-ss",
            &format!("{start:.6}"),
            "-copyts",
            "-i",
        ])
        .arg(path)
        .args([
            "-an",
            "-sn",
            "-dn",
            "-map",
            "0:v:0",
            "-vf",
            &format!("trim=end={end:.6},showinfo"),
            "-fps_mode",
            "passthrough",
            "-f",
            "rawvideo",
            "-pix_fmt",
            "rgb24",
            "pipe:1",
        ])
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let mut child = command.spawn().map_err(|e| DatasetError::FfmpegMissing {
        program: "ffmpeg",
        reason: e.to_string(),
    })?;
    let mut stderr_pipe = child.stderr.take().expect("piped");
    let stderr_reader = std::thread::spawn(move || {
        let mut text = Vec::new();
        let _ = stderr_pipe.read_to_end(&mut text);
        text
    });
    let mut raw = Vec::new();
    let read = child.stdout.take().expect("piped").read_to_end(&mut raw);
    let status = child.wait();
    let stderr = stderr_reader.join().unwrap_or_default();
    let failed = |reason: String| DatasetError::VideoDecode {
        path: path.to_path_buf(),
        reason,
    };
    match (read, status) {
        (Ok(_), Ok(s)) if s.success() => {}
        (Err(e), _) | (_, Err(e)) => return Err(failed(e.to_string())),
        _ => return Err(failed(last_line(&stderr, "ffmpeg failed"))),
    }
    let frame_bytes = info.width as usize * info.height as usize * 3;
    let stderr = String::from_utf8_lossy(&stderr);
    let decoded_times = showinfo_times(&stderr)
        .ok_or_else(|| failed("ffmpeg's showinfo log could not be read".into()))?;
    if raw.len() != decoded_times.len() * frame_bytes {
        return Err(failed(format!(
            "ffmpeg returned {} bytes for {} frames of {}x{} RGB",
            raw.len(),
            decoded_times.len(),
            info.width,
            info.height
        )));
    }
    let Some((&t0, &t_last)) = decoded_times.first().zip(decoded_times.last()) else {
        return Err(DatasetError::TimestampOutsideVideo {
            path: path.to_path_buf(),
            timestamp: first,
            first: 0.0,
            last: 0.0,
        });
    };
    times
        .iter()
        .map(|&t| {
            let (index, distance) = decoded_times
                .iter()
                .map(|&d| (d - t).abs())
                .enumerate()
                .fold(
                    (0, f64::INFINITY),
                    |best, (i, d)| {
                        if d < best.1 {
                            (i, d)
                        } else {
                            best
                        }
                    },
                );
            if distance < TOLERANCE_S {
                let data = raw[index * frame_bytes..(index + 1) * frame_bytes].to_vec();
                return Ok(RgbImage {
                    width: info.width,
                    height: info.height,
                    data,
                });
            }
            if t > t_last || t < t0 {
                return Err(DatasetError::TimestampOutsideVideo {
                    path: path.to_path_buf(),
                    timestamp: t,
                    first: t0,
                    last: t_last,
                });
            }
            Err(DatasetError::FrameTimestamp {
                path: path.to_path_buf(),
                timestamp: t,
                nearest: decoded_times[index],
                tolerance_s: TOLERANCE_S,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn showinfo_times_are_exact_rationals() {
        let log = "[Parsed_showinfo_1 @ 0x1] config in time_base: 1/10240, frame_rate: 5/1\n\
                   frame=    1 fps=0.0 [Parsed_showinfo_1 @ 0x1] n:   0 pts:  20480 pts_time:2  pos: 1\n\
                   [Parsed_showinfo_1 @ 0x1] color_range:tv\n\
                   [Parsed_showinfo_1 @ 0x1] n:   1 pts:  22528 pts_time:2.2 pos: 2\n";
        assert_eq!(showinfo_times(log), Some(vec![2.0, 2.2]));
    }
}
