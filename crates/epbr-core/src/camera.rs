//! Pinhole camera and the conventions of channel folders.

use glam::{Mat3, Mat4, Vec3};

/// Focal length in pixels of an image `height` pixels tall with vertical field of view
/// `fov_y` (radians): f = (H/2) / tan(fov_y/2). One pixel at the image centre subtends
/// 1/f radians.
pub fn focal_length_px(height: usize, fov_y: f32) -> f32 {
    (height.max(1) as f32 * 0.5) / (fov_y * 0.5).tan().max(1e-6)
}

/// What the irradiance channel holds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum IrradianceKind {
    /// E/π of a white Lambertian (diffuse = albedo × irradiance, Mitsuba's and the shared
    /// scenes' convention): the compositor applies its diffuse model (`settings.diffuse`).
    #[default]
    Lambert,
    /// The material's own diffuse response per unit base colour, view dependence included
    /// (Cycles' DiffDir + DiffInd, whose diffuse is DiffCol × (DiffDir + DiffInd)): the
    /// compositor applies no diffuse model of its own (Lambert's factor 1).
    Shaded,
}

/// Space the normal channel is expressed in.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum NormalSpace {
    /// World space (transformed to camera space with the rotation of `camera_to_world`).
    World,
    /// Camera space (−Z forward, +Y up, +X right).
    Camera,
}

/// Meaning of the depth channel.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DepthKind {
    /// Euclidean distance from the camera centre to the hit.
    Distance,
    /// Planar depth along the camera's −Z axis.
    Z,
}

/// A pinhole camera looking down its local −Z with +Y up (OpenGL convention).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Camera {
    /// Image width in pixels.
    pub width: usize,
    /// Image height in pixels.
    pub height: usize,
    /// Vertical field of view, radians, in (0, π).
    pub fov_y: f32,
    /// Camera-to-world transform (column 3 = position).
    pub camera_to_world: Mat4,
    /// Space of the normal channel as read.
    pub normal_space: NormalSpace,
    /// Convention of the depth channel as read.
    pub depth: DepthKind,
    /// What the irradiance channel holds.
    pub irradiance: IrradianceKind,
}

impl Camera {
    /// A camera at the origin looking down −Z with the given vertical field of view.
    pub fn looking_down_z(width: usize, height: usize, fov_y_deg: f32) -> Self {
        Self {
            width,
            height,
            fov_y: fov_y_deg.to_radians(),
            camera_to_world: Mat4::IDENTITY,
            normal_space: NormalSpace::Camera,
            depth: DepthKind::Distance,
            irradiance: IrradianceKind::Lambert,
        }
    }

    /// Focal length in pixels, see [`focal_length_px`].
    pub fn focal_px(&self) -> f32 {
        focal_length_px(self.height, self.fov_y)
    }

    /// Unit view ray (camera space) through the centre of pixel (i, j), j from the top:
    /// normalize(x_ndc·tan(fov/2)·W/H, y_ndc·tan(fov/2), −1).
    pub fn ray_dir(&self, i: f32, j: f32) -> Vec3 {
        let f = self.focal_px();
        let x = (i + 0.5) - self.width as f32 * 0.5;
        let y = self.height as f32 * 0.5 - (j + 0.5);
        Vec3::new(x / f, y / f, -1.0).normalize()
    }

    /// Project a camera-space point to continuous pixel coordinates (i, j) (pixel centres
    /// at +0.5); `None` behind the camera.
    pub fn project(&self, p: Vec3) -> Option<(f32, f32)> {
        if p.z >= -1e-6 {
            return None;
        }
        let f = self.focal_px();
        let w = -p.z;
        Some((p.x / w * f + self.width as f32 * 0.5, self.height as f32 * 0.5 - p.y / w * f))
    }

    /// Rotation part of world → camera.
    pub fn world_to_camera_rotation(&self) -> Mat3 {
        Mat3::from_mat4(self.camera_to_world).transpose()
    }
}
