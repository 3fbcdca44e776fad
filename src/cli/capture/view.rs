//! The live view while capturing: the camera image with what was found
//! drawn on it, and a line saying what is being done, on the same page,
//! guard and token as a session's live view (`[view]`).

use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::Result;
use opencv::core::{Mat, Size, Vector};
use opencv::imgcodecs;
use opencv::imgproc;
use opencv::prelude::*;
use tokio::sync::watch;

use crate::config::Settings;
use crate::view::{self, Scene, Snapshot, ViewServer};

/// How often the page's image is replaced, at most.
const IMAGE_PERIOD: Duration = Duration::from_millis(200);
/// Images wider than this are scaled down for the page.
const IMAGE_WIDTH: i32 = 960;

/// A running camera view (or none, with `[view]` off or `--no-view`).
pub(super) struct CameraView {
    runtime: tokio::runtime::Runtime,
    server: Option<ViewServer>,
    snapshots: watch::Sender<Arc<Snapshot>>,
    images: watch::Sender<Option<Arc<Vec<u8>>>>,
    shown: Option<Instant>,
}

impl CameraView {
    /// Serve the view of `settings` showing the camera `source`.
    pub fn start(settings: &Settings, source: &str, what: &str) -> Result<Self> {
        let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
        let (snapshots, rx) = watch::channel(Arc::new(Snapshot::default()));
        let (images, preview) = watch::channel(None);
        let server = match &settings.view {
            Some(v) => {
                let mut opts = crate::cli::session::serve_options(settings, v, Default::default())?;
                opts.preview = Some(preview);
                let mut scene = Scene::new(settings, what, source, v.rate_hz);
                scene.preview = true;
                let controls = crate::operator::Controls::new(settings);
                let server = runtime
                    .block_on(view::serve(opts, scene, rx, controls))
                    .map_err(|e| crate::cli::session::bind_refused(e, settings))?;
                eprintln!("live view at {}", server.url());
                Some(server)
            }
            None => None,
        };
        Ok(Self {
            runtime,
            server,
            snapshots,
            images,
            shown: None,
        })
    }

    /// Show `note` at once, and `image` (drawn on by the caller) unless one
    /// was shown less than [`IMAGE_PERIOD`] ago.
    pub fn show(&mut self, image: &Mat, note: &str) -> Result<()> {
        if self.server.is_none() {
            return Ok(());
        }
        self.snapshots.send_modify(|s| {
            if s.note.as_deref() != Some(note) {
                let mut next = (**s).clone();
                next.note = Some(note.to_string());
                *s = Arc::new(next);
            }
        });
        if self.shown.is_some_and(|t| t.elapsed() < IMAGE_PERIOD) {
            return Ok(());
        }
        self.shown = Some(Instant::now());
        let small = if image.cols() > IMAGE_WIDTH {
            let h = image.rows() * IMAGE_WIDTH / image.cols();
            let mut out = Mat::default();
            imgproc::resize(
                image,
                &mut out,
                Size::new(IMAGE_WIDTH, h),
                0.0,
                0.0,
                imgproc::INTER_AREA,
            )?;
            out
        } else {
            image.clone()
        };
        let mut jpeg = Vector::<u8>::new();
        imgcodecs::imencode(
            ".jpg",
            &small,
            &mut jpeg,
            &Vector::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, 80]),
        )?;
        self.images.send_replace(Some(Arc::new(jpeg.to_vec())));
        Ok(())
    }

    /// Tell the page the capture ended (`how`), close its stream, and stop serving.
    pub fn finish(self, how: &str) {
        let Some(server) = self.server else { return };
        self.snapshots
            .send_modify(|s| Arc::make_mut(s).ended = Some(how.to_string()));
        // The page's stream closes after the last state, once no one can send more.
        drop(self.snapshots);
        drop(self.images);
        self.runtime.block_on(server.stop());
    }
}
