//! Episodes you can watch: one H.264 MP4 per closed-loop episode, written by
//! the system `ffmpeg` program (Debian's `ffmpeg` package; no codec here).
//!
//! Each video frame is one env step: the rendered `corner` camera on the
//! left, the current target's demonstration frame on the right, and a
//! caption strip below with the task, episode, control step, the chosen
//! plan's score `J` and the 7-d distances to the goal and to the target (and
//! which demonstration point is targeted). The
//! caption is drawn with DejaVu Sans (Debian's `fonts-dejavu-core`). A video
//! is written to `.NAME.partial` and renamed into place when ffmpeg has
//! finished, so a half-written file never has the final name.

use crate::closed_loop::{Choice, Demonstrations, PlanEpisode};
use crate::targets::{Located, TargetSpec};
use ab_glyph::{Font, FontVec, PxScale, ScaleFont};
use plannable_core::fsutil::partial_path;
use plannable_core::protocol::FRAME_SIZE;
use plannable_sim::Frame;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};

/// The font the captions are drawn with.
pub const CAPTION_FONT: &str = "/usr/share/fonts/truetype/dejavu/DejaVuSans.ttf";
/// Video frames per second (one frame per env step: 4x slower than the
/// simulated 80 env steps per second).
pub const FPS: u32 = 20;
/// Height of the caption strip in pixels.
const CAPTION_HEIGHT: usize = 40;
/// Width of a video frame: the camera and the target side by side.
const WIDTH: usize = 2 * FRAME_SIZE;
/// Height of a video frame.
const HEIGHT: usize = FRAME_SIZE + CAPTION_HEIGHT;

/// What can stop a video.
#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    /// The caption font is not installed.
    #[error("cannot read the caption font {path} (install Debian's fonts-dejavu-core, as `make setup` does)")]
    Font {
        /// The font file.
        path: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
    /// The font file is not a font.
    #[error("{path} is not a usable font")]
    BadFont {
        /// The font file.
        path: PathBuf,
    },
    /// ffmpeg could not be started.
    #[error("cannot run `ffmpeg` to write {path} (install Debian's ffmpeg, as `make setup` does)")]
    Spawn {
        /// The video being written.
        path: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
    /// ffmpeg failed.
    #[error("ffmpeg failed writing {path} ({status}): {stderr}")]
    Ffmpeg {
        /// The video being written.
        path: PathBuf,
        /// Its exit status.
        status: String,
        /// What it printed.
        stderr: String,
    },
    /// Writing frames to ffmpeg, or moving the finished file, failed.
    #[error("cannot write {path}")]
    Io {
        /// The video being written.
        path: PathBuf,
        /// The operating system's reason.
        source: std::io::Error,
    },
}

impl plannable_core::Classify for VideoError {
    /// A missing program or font is the installation's; the rest fail at run time.
    fn is_input_error(&self) -> bool {
        matches!(self, VideoError::Font { .. } | VideoError::Spawn { .. })
    }
}

/// Which episodes of a run are recorded, and where.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct VideoSettings {
    /// The folder the videos go to.
    pub dir: PathBuf,
    /// Episodes `e < episodes` of every task are recorded.
    pub episodes: u64,
}

impl VideoSettings {
    /// The video of `task` episode `episode`, if it is recorded.
    pub fn path_for(&self, task: &str, episode: u64) -> Option<PathBuf> {
        (episode < self.episodes).then(|| self.dir.join(format!("{task}-e{episode}.mp4")))
    }
}

/// One episode's video being written.
pub struct EpisodeVideo {
    path: PathBuf,
    partial: PathBuf,
    ffmpeg: Option<Child>,
    stdin: Option<ChildStdin>,
    font: FontVec,
    title: String,
    frames: usize,
}

impl EpisodeVideo {
    /// Starts `ffmpeg` writing `path`; `title` (e.g. the task and episode)
    /// leads every caption.
    pub fn start(path: &Path, title: &str) -> Result<EpisodeVideo, VideoError> {
        let font_path = PathBuf::from(CAPTION_FONT);
        let bytes = std::fs::read(&font_path).map_err(|source| VideoError::Font {
            path: font_path.clone(),
            source,
        })?;
        let font =
            FontVec::try_from_vec(bytes).map_err(|_| VideoError::BadFont { path: font_path })?;
        if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir).map_err(|source| VideoError::Io {
                path: path.to_path_buf(),
                source,
            })?;
        }
        let partial = partial_path(path);
        let mut ffmpeg = Command::new("ffmpeg")
            .args([
                "-y",
                "-loglevel",
                "error",
                "-f",
                "rawvideo",
                "-pix_fmt",
                "rgb24",
            ])
            .args(["-s", &format!("{WIDTH}x{HEIGHT}"), "-r", &FPS.to_string()])
            .args(["-i", "-", "-an", "-c:v", "libx264", "-pix_fmt", "yuv420p"])
            .args(["-preset", "veryfast", "-crf", "23", "-f", "mp4"])
            .arg(&partial)
            .stdin(Stdio::piped())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .map_err(|source| VideoError::Spawn {
                path: path.to_path_buf(),
                source,
            })?;
        let stdin = ffmpeg.stdin.take();
        Ok(EpisodeVideo {
            path: path.to_path_buf(),
            partial,
            ffmpeg: Some(ffmpeg),
            stdin,
            font,
            title: title.to_string(),
            frames: 0,
        })
    }

    /// Appends one frame: `camera` beside `target` (black when there is
    /// none), with `caption` after the title.
    pub fn push(
        &mut self,
        camera: &Frame,
        target: Option<&Frame>,
        caption: &str,
    ) -> Result<(), VideoError> {
        let mut rgb = vec![0u8; WIDTH * HEIGHT * 3];
        paste(&mut rgb, camera, 0);
        if let Some(target) = target {
            paste(&mut rgb, target, FRAME_SIZE);
        }
        let text = format!("{}  {caption}", self.title);
        draw_text(&mut rgb, &self.font, &text, 6, FRAME_SIZE + 8);
        let io = |source| VideoError::Io {
            path: self.path.clone(),
            source,
        };
        self.stdin
            .as_mut()
            .expect("frames are pushed before finish")
            .write_all(&rgb)
            .map_err(io)?;
        self.frames += 1;
        Ok(())
    }

    /// Frames pushed so far.
    pub fn frames(&self) -> usize {
        self.frames
    }

    /// Waits for ffmpeg and moves the finished video into place.
    pub fn finish(mut self) -> Result<PathBuf, VideoError> {
        drop(self.stdin.take());
        let out = self
            .ffmpeg
            .take()
            .expect("finish runs once")
            .wait_with_output()
            .map_err(|source| VideoError::Io {
                path: self.path.clone(),
                source,
            })?;
        if !out.status.success() {
            return Err(VideoError::Ffmpeg {
                path: self.path.clone(),
                status: out.status.to_string(),
                stderr: String::from_utf8_lossy(&out.stderr).trim().to_string(),
            });
        }
        std::fs::rename(&self.partial, &self.path).map_err(|source| VideoError::Io {
            path: self.path.clone(),
            source,
        })?;
        Ok(self.path.clone())
    }
}

impl Drop for EpisodeVideo {
    /// A video abandoned before [`EpisodeVideo::finish`] (the episode
    /// failed): stop ffmpeg and remove the partial file.
    fn drop(&mut self) {
        if let Some(mut ffmpeg) = self.ffmpeg.take() {
            drop(self.stdin.take());
            let _ = ffmpeg.kill();
            let _ = ffmpeg.wait();
            let _ = std::fs::remove_file(&self.partial);
        }
    }
}

/// What an episode's video shows beside the camera: the target frames of
/// its demonstrations.
pub struct TargetFrames<'d> {
    demos: &'d Demonstrations,
    target: &'d TargetSpec,
}

impl<'d> TargetFrames<'d> {
    /// The target frames of `demos` (recorded with frames) for `target`.
    pub fn new(demos: &'d Demonstrations, target: &'d TargetSpec) -> TargetFrames<'d> {
        TargetFrames { demos, target }
    }

    /// The frame of the targeted demonstration point.
    pub fn frame(&self, located: Located) -> Option<&'d Frame> {
        let demo = match self.target {
            TargetSpec::Goal { .. } => self.demos.other.as_ref().unwrap_or(&self.demos.own),
            TargetSpec::Subgoal { .. } => &self.demos.own,
        };
        let step = *demo.point_steps().get(located.target)?;
        demo.frames.get(step)
    }
}

/// An episode being filmed: its video and the demonstration frames of its
/// targets. A frame that cannot be written keeps its error for
/// [`Filming::finish`], so filming never interrupts the episode.
pub struct Filming<'d> {
    video: EpisodeVideo,
    targets: TargetFrames<'d>,
    error: Option<VideoError>,
}

impl<'d> Filming<'d> {
    /// Films into `video`, showing the target frames of `targets`.
    pub fn new(video: EpisodeVideo, targets: TargetFrames<'d>) -> Filming<'d> {
        Filming {
            video,
            targets,
            error: None,
        }
    }

    /// Shows `camera` beside the frame of the target at `located` (none
    /// after the last decision), captioned.
    pub fn show(&mut self, camera: &Frame, located: Option<Located>, caption: &str) {
        if self.error.is_none() {
            let target = located.and_then(|l| self.targets.frame(l));
            if let Err(e) = self.video.push(camera, target, caption) {
                self.error = Some(e);
            }
        }
    }

    /// Finishes the video: its path, or the first error while filming.
    pub fn finish(self) -> Result<PathBuf, VideoError> {
        match self.error {
            Some(e) => Err(e),
            None => self.video.finish(),
        }
    }
}

/// The filming of episode `ep` into `path` (none without a path), showing
/// the target frames of `demos` (recorded with frames) for `target`.
pub fn start_filming<'d>(
    path: Option<&Path>,
    ep: &PlanEpisode,
    demos: &'d Demonstrations,
    target: &'d TargetSpec,
) -> Result<Option<Filming<'d>>, VideoError> {
    path.map(|path| {
        let title = format!("{} e{}", ep.task.name(), ep.episode);
        let video = EpisodeVideo::start(path, &title)?;
        Ok(Filming::new(video, TargetFrames::new(demos, target)))
    })
    .transpose()
}

/// The caption of a decision at control step `step`.
pub fn caption(
    step: usize,
    choice: &Choice,
    distance_to_goal: f64,
    distance_to_target: f64,
) -> String {
    format!(
        "step {step}  J {:.4}  goal {:.3} m  target {:.3} m (point {})",
        choice.score, distance_to_goal, distance_to_target, choice.located.target
    )
}

/// Copies a 256x256 frame into the video frame at column `x0`.
fn paste(rgb: &mut [u8], frame: &Frame, x0: usize) {
    let (w, h) = (frame.width as usize, frame.height as usize);
    for y in 0..h.min(FRAME_SIZE) {
        let src = &frame.rgb[y * w * 3..(y * w + w.min(FRAME_SIZE)) * 3];
        let at = (y * WIDTH + x0) * 3;
        rgb[at..at + src.len()].copy_from_slice(src);
    }
}

/// Draws `text` in white at `(x, y)` (top left of the line), clipped to the frame.
fn draw_text(rgb: &mut [u8], font: &FontVec, text: &str, x: usize, y: usize) {
    let scale = PxScale::from(15.0);
    let scaled = font.as_scaled(scale);
    let mut caret = x as f32;
    let baseline = y as f32 + scaled.ascent();
    let mut previous = None;
    for c in text.chars() {
        let id = scaled.glyph_id(c);
        if let Some(prev) = previous {
            caret += scaled.kern(prev, id);
        }
        let glyph = id.with_scale_and_position(scale, ab_glyph::point(caret, baseline));
        caret += scaled.h_advance(id);
        previous = Some(id);
        if let Some(outline) = font.outline_glyph(glyph) {
            let bounds = outline.px_bounds();
            outline.draw(|gx, gy, coverage| {
                let px = bounds.min.x as i64 + gx as i64;
                let py = bounds.min.y as i64 + gy as i64;
                if (0..WIDTH as i64).contains(&px) && (0..HEIGHT as i64).contains(&py) {
                    let at = (py as usize * WIDTH + px as usize) * 3;
                    let v = (coverage.clamp(0.0, 1.0) * 255.0) as u8;
                    for channel in &mut rgb[at..at + 3] {
                        *channel = (*channel).max(v);
                    }
                }
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frame_history::uniform_frame as frame;

    /// Decodes `path` with ffmpeg to raw RGB and counts the frames.
    fn decoded_frames(path: &Path) -> usize {
        let out = Command::new("ffmpeg")
            .args(["-loglevel", "error", "-i"])
            .arg(path)
            .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
            .output()
            .expect("ffmpeg runs");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert_eq!(out.stdout.len() % (WIDTH * HEIGHT * 3), 0);
        out.stdout.len() / (WIDTH * HEIGHT * 3)
    }

    #[test]
    fn a_video_decodes_to_the_frames_pushed_and_appears_only_when_finished() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("videos/reach-e0.mp4");
        let mut video = EpisodeVideo::start(&path, "reach e0").unwrap();
        for i in 0..7u8 {
            let target = frame(200);
            video
                .push(
                    &frame(i * 30),
                    (i % 2 == 0).then_some(&target),
                    &format!("step {i}"),
                )
                .unwrap();
        }
        assert_eq!(video.frames(), 7);
        assert!(!path.exists(), "no final name before ffmpeg has finished");
        assert_eq!(video.finish().unwrap(), path);
        assert!(!partial_path(&path).exists());
        assert_eq!(decoded_frames(&path), 7);
    }

    #[test]
    fn captions_are_drawn_in_the_strip_below_the_frames() {
        let font = FontVec::try_from_vec(std::fs::read(CAPTION_FONT).unwrap()).unwrap();
        let mut rgb = vec![0u8; WIDTH * HEIGHT * 3];
        draw_text(&mut rgb, &font, "step 12", 6, FRAME_SIZE + 8);
        let lit = |rows: std::ops::Range<usize>| {
            rows.flat_map(|y| (0..WIDTH).map(move |x| (y * WIDTH + x) * 3))
                .filter(|&at| rgb[at] > 0)
                .count()
        };
        assert!(lit(FRAME_SIZE..HEIGHT) > 50, "the caption is visible");
        assert_eq!(lit(0..FRAME_SIZE), 0, "and stays in its strip");
    }

    #[test]
    fn only_the_first_episodes_of_each_task_are_recorded() {
        let v = VideoSettings {
            dir: "out".into(),
            episodes: 2,
        };
        assert_eq!(
            v.path_for("reach", 1),
            Some(PathBuf::from("out/reach-e1.mp4"))
        );
        assert_eq!(v.path_for("reach", 2), None);
    }
}
