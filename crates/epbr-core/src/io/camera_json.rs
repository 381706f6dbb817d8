//! `camera.json`: the camera and the conventions of the channels beside it.

use super::*;

/// Parsed `camera.json`.
#[derive(serde::Deserialize)]
pub(crate) struct CameraJson {
    pub(crate) width: Option<usize>,
    pub(crate) height: Option<usize>,
    pub(crate) fov_y_deg: f32,
    pub(crate) camera_to_world: [[f32; 4]; 4],
    #[serde(default = "default_normal_space")]
    pub(crate) normal_space: NormalSpace,
    #[serde(default = "default_depth")]
    pub(crate) depth: DepthKind,
    #[serde(default)]
    pub(crate) irradiance: IrradianceKind,
}

pub(crate) fn default_normal_space() -> NormalSpace {
    NormalSpace::World
}
pub(crate) fn default_depth() -> DepthKind {
    DepthKind::Distance
}

/// Read `camera.json` (row-major camera-to-world, column 3 = position).
pub fn read_camera(path: &Path) -> Result<Camera> {
    let text = std::fs::read_to_string(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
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
