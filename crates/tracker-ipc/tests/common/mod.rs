//! Shared fixtures of the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

use tracker_ipc::{DevicePoints, IpcSettings, Source, TrackedTip};

static COUNTER: AtomicUsize = AtomicUsize::new(0);

/// An isolated iceoryx2 world: unique prefix, own root directory (removed on drop).
pub struct World {
    /// Settings to hand to publishers and subscribers.
    pub settings: IpcSettings,
    root: tempfile::TempDir,
}

impl World {
    /// A fresh world; `tag` only makes names readable.
    pub fn new(tag: &str) -> Self {
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let prefix = format!("hmt{}_{tag}_{n}_", std::process::id());
        let root = tempfile::Builder::new()
            .prefix("hmmarl-iox2-")
            .tempdir()
            .expect("temp dir");
        let settings = IpcSettings::isolated(&prefix, root.path());
        // Killed children leave resources that the next node cleans up, with warnings.
        tracker_ipc::iceoryx2::prelude::set_log_level(
            tracker_ipc::iceoryx2::prelude::LogLevel::Error,
        );
        Self { settings, root }
    }

    /// Root directory of the iceoryx2 files.
    pub fn root(&self) -> &Path {
        self.root.path()
    }

    /// Removes the domain's persistent node counter, then lists what is left (must be nothing
    /// once every port and node of the world has been dropped).
    pub fn teardown(&self) -> Vec<PathBuf> {
        self.settings
            .remove_domain_segment()
            .expect("remove domain segment");
        self.leftovers()
    }

    /// Shared-memory objects and files left behind under this world's prefix / root.
    pub fn leftovers(&self) -> Vec<PathBuf> {
        let mut found = Vec::new();
        if let Ok(entries) = std::fs::read_dir("/dev/shm") {
            for e in entries.flatten() {
                if e.file_name()
                    .to_string_lossy()
                    .starts_with(&self.settings.prefix)
                {
                    found.push(e.path());
                }
            }
        }
        let mut stack = vec![self.root.path().to_path_buf()];
        while let Some(dir) = stack.pop() {
            if let Ok(entries) = std::fs::read_dir(&dir) {
                for e in entries.flatten() {
                    let path = e.path();
                    if path.is_dir() {
                        stack.push(path);
                    } else {
                        found.push(path);
                    }
                }
            }
        }
        found.sort();
        found
    }
}

impl Drop for World {
    /// Best effort, also when a test failed before `teardown`: nothing of this world stays in
    /// /dev/shm (the root directory goes with the `TempDir`).
    fn drop(&mut self) {
        let _ = self.settings.remove_domain_segment();
    }
}

/// A deterministic valid tip for frame `i`.
pub fn tip(i: u64, capture_time_ns: u64) -> TrackedTip {
    let f = i as f32;
    TrackedTip {
        sequence: i,
        capture_time_ns,
        source: Source::Camera,
        image_size_mm: [200.0, 150.0],
        guidewire: DevicePoints::new(
            &[
                [10.0 + 0.25 * f, 20.0 + 0.125 * f],
                [9.0 + 0.25 * f, 21.0],
                [8.0, 22.0],
            ],
            0.95,
        )
        .unwrap(),
        catheter: DevicePoints::new(&[[5.5, 30.0 + 0.5 * f], [5.0, 31.0]], 0.5).unwrap(),
    }
}
