//! `camera.json`: the camera and the conventions of the channels beside it.

use super::*;

/// Parsed `camera.json`.
#[derive(serde::Deserialize)]
pub(crate) struct CameraJson {
    pub(crate) width: Option<usize>,
    pub(crate) height: Option<usize>,
    pub(crate) fov_y_deg: f32,
    pub(crate) camera_to_world: [[f32; 4]; 4],
    /// Required: renderers differ, so the convention is never guessed.
    pub(crate) normal_space: NormalSpace,
    /// Required, as `normal_space`.
    pub(crate) depth: DepthKind,
    #[serde(default)]
    pub(crate) irradiance: IrradianceKind,
}

/// The largest JSON description read (a camera or probe file is a few hundred bytes).
const JSON_MAX_BYTES: u64 = 1 << 20;

/// The text of a small JSON description: a regular file (not a FIFO, a device or a
/// link to one) of at most 1 MiB, so a wrong file neither hangs the run nor fills memory.
pub(crate) fn read_json_text(path: &Path) -> Result<String> {
    let meta = std::fs::metadata(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
    let refuse = |why: String| Error::Io { path: path.to_path_buf(), source: std::io::Error::other(why) };
    if !meta.is_file() {
        return Err(refuse("not a regular file".into()));
    }
    if meta.len() > JSON_MAX_BYTES {
        return Err(refuse(format!("{} bytes, more than the {JSON_MAX_BYTES} a description may have", meta.len())));
    }
    std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })
}

/// Whether a 3×3 rotation is usable: finite, with a determinant far from 0 (an all-zero
/// or rank-deficient matrix maps every direction onto a plane or a point).
pub(crate) fn is_regular(m: glam::Mat3) -> bool {
    m.is_finite() && m.determinant().abs() > 1e-6
}

/// Read `camera.json` (row-major camera-to-world, column 3 = position).
pub fn read_camera(path: &Path) -> Result<Camera> {
    let text = read_json_text(path)?;
    let c: CameraJson =
        serde_json::from_str(&text).map_err(|e| Error::Camera { path: path.to_path_buf(), message: e.to_string() })?;
    if !(c.fov_y_deg.is_finite() && c.fov_y_deg > 0.0 && c.fov_y_deg < 180.0) {
        return Err(Error::Camera {
            path: path.to_path_buf(),
            message: format!("fov_y_deg must be in (0, 180), got {}", c.fov_y_deg),
        });
    }
    let m = c.camera_to_world;
    if m.iter().flatten().any(|x| !x.is_finite()) {
        return Err(Error::Camera {
            path: path.to_path_buf(),
            message: "camera_to_world has non-finite entries".into(),
        });
    }
    let rows = m.map(Vec4::from_array);
    let camera_to_world = Mat4::from_cols(rows[0], rows[1], rows[2], rows[3]).transpose();
    let rotation = glam::Mat3::from_mat4(camera_to_world);
    if !is_regular(rotation) {
        return Err(Error::Camera {
            path: path.to_path_buf(),
            message: format!(
                "camera_to_world's rotation is singular (determinant {:e}): its first three columns must be the camera's axes",
                rotation.determinant()
            ),
        });
    }
    Ok(Camera {
        width: c.width.unwrap_or(0),
        height: c.height.unwrap_or(0),
        fov_y: c.fov_y_deg.to_radians(),
        camera_to_world,
        normal_space: c.normal_space,
        depth: c.depth,
        irradiance: c.irradiance,
    })
}
