//! What the workspace's test crates share (each includes this file with
//! `#[path = "../../../tests/common/mod.rs"] mod common;`): the shared scenes and the
//! repository's own paths.
#![allow(dead_code)]

use epbr_core::io::{read_rgb_exr, FolderSource};
use epbr_core::{ChannelSource, LoadOptions, Scene};
use glam::Vec3;
use std::path::{Path, PathBuf};

/// The workspace root.
pub fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A path inside the workspace (`assets/shopfront`, `tests/fixtures/blender`, …).
pub fn repo(path: &str) -> PathBuf {
    root().join(path)
}

/// The folder of shared scene `name` (`../shared/scenes/<name>` beside the workspace), or
/// `None` with a message; with `EPBR_REQUIRE_SHARED=1` (CI) a missing scene fails instead.
pub fn shared_dir(name: &str) -> Option<PathBuf> {
    let dir = root().join("../shared/scenes").join(name);
    if !dir.is_dir() {
        assert!(
            std::env::var("EPBR_REQUIRE_SHARED").map_or(true, |v| v != "1"),
            "EPBR_REQUIRE_SHARED=1 but {} is missing",
            dir.display()
        );
        eprintln!("{}: not present, skipped", dir.display());
        return None;
    }
    Some(dir)
}

/// Shared scene `name`, loaded with the default options (see [`shared_dir`]).
pub fn shared_scene(name: &str) -> Option<Scene> {
    let dir = shared_dir(name)?;
    Some(FolderSource::new(&dir).load(&LoadOptions::default()).expect("load shared scene").scene)
}

/// Shared scene `name` and its path-traced `beauty.exr`.
pub fn shared_scene_with_beauty(name: &str) -> Option<(Scene, Vec<Vec3>)> {
    let dir = shared_dir(name)?;
    let scene = FolderSource::new(&dir).load(&LoadOptions::default()).expect("load shared scene").scene;
    let (_, _, beauty) = read_rgb_exr(&dir.join("beauty.exr"), 1 << 28).expect("beauty.exr");
    Some((scene, beauty))
}
