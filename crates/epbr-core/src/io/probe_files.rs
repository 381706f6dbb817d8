//! The radiance probe beside the channels: `environment.exr`, `environment.json` and
//! `environment_distance.exr`, read and written.

use super::*;

/// Parsed `environment.json`.
#[derive(serde::Deserialize)]
pub(crate) struct ProbeJson {
    pub(crate) projection: String,
    pub(crate) position: [f32; 3],
    #[serde(default = "identity3")]
    pub(crate) to_world: [[f32; 3]; 3],
}

pub(crate) fn identity3() -> [[f32; 3]; 3] {
    [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
}

/// Read the radiance probe of a folder: `environment.exr` (equirect RGB) with
/// `environment.json` (`projection`, `position`, row-major `to_world`) and, optionally,
/// `environment_distance.exr` (same size, one channel). `None` when the folder has no
/// `environment.exr`; an error names the file when one part is missing or malformed.
pub fn read_probe(
    dir: &Path,
    options: &LoadOptions,
) -> Result<Option<(crate::probe::Probe, crate::probe::ProbeSanitized, String)>> {
    let exr_path = dir.join("environment.exr");
    if !exr_path.is_file() {
        return Ok(None);
    }
    let json_path = dir.join("environment.json");
    let text = read_json_text(&json_path)?;
    let bad = |message: String| Error::Probe { path: json_path.clone(), message };
    let j: ProbeJson = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
    if !j.projection.eq_ignore_ascii_case("equirect") {
        return Err(bad(format!("projection '{}' is not supported (only \"equirect\")", j.projection)));
    }
    if j.position.iter().chain(j.to_world.iter().flatten()).any(|x| !x.is_finite()) {
        return Err(bad("position and to_world must be finite".into()));
    }
    let rows = j.to_world.map(Vec3::from_array);
    let to_world = glam::Mat3::from_cols(rows[0], rows[1], rows[2]).transpose();
    if !is_regular(to_world) {
        return Err(bad(format!(
            "to_world is singular (determinant {:e}): its columns must be the probe's axes in world space",
            to_world.determinant()
        )));
    }
    let raw = read_exr(&exr_path, options.max_pixels)?;
    let chs: Vec<&RawChannel> = raw.channels.iter().collect();
    let mut note = None;
    let radiance = pick_rgb(&exr_path, &chs, &mut note)?;
    let dist_path = dir.join("environment_distance.exr");
    let distance = if dist_path.is_file() {
        let raw_d = read_exr(&dist_path, options.max_pixels)?;
        if (raw_d.width, raw_d.height) != (raw.width, raw.height) {
            return Err(Error::SizeMismatch {
                path: dist_path,
                width: raw_d.width,
                height: raw_d.height,
                reference: exr_path.display().to_string(),
                expected_width: raw.width,
                expected_height: raw.height,
            });
        }
        let chs: Vec<&RawChannel> = raw_d.channels.iter().collect();
        Some(pick_scalar(&dist_path, &chs, &mut note)?)
    } else {
        None
    };
    if options.strict {
        let bad = radiance.iter().filter(|x| !x.is_finite()).count() as u64;
        if bad > 0 {
            return Err(Error::NonFinite { path: exr_path, count: bad });
        }
        let bad = distance.as_ref().map_or(0, |d| d.iter().filter(|x| x.is_nan()).count()) as u64;
        if bad > 0 {
            return Err(Error::NonFinite { path: dist_path, count: bad });
        }
    }
    let origin = match &distance {
        Some(_) => format!("{} + {} (parallax-corrected)", exr_path.display(), dist_path.display()),
        None => format!("{} (at infinity: no environment_distance.exr)", exr_path.display()),
    };
    let position = Vec3::from_array(j.position);
    let (probe, report) = crate::probe::Probe::new(raw.width, raw.height, radiance, distance, position, to_world);
    Ok(Some((probe, report, origin)))
}

/// Write a radiance probe into a folder as `environment.exr`, `environment.json` and,
/// with a distance map, `environment_distance.exr` (+∞ written as the 1e9 convention).
pub fn write_probe(dir: &Path, probe: &crate::probe::Probe) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|source| Error::Io { path: dir.to_path_buf(), source })?;
    let (w, h) = (probe.radiance.width, probe.radiance.height);
    write_rgb_exr(&dir.join("environment.exr"), w, h, &probe.radiance.texels, false)?;
    if let Some(d) = &probe.distance {
        let d: Vec<f32> = d.iter().map(|x| if x.is_finite() { *x } else { crate::scene::DISTANCE_ESCAPE }).collect();
        write_scalar_exr(&dir.join("environment_distance.exr"), w, h, "Y", &d)?;
    }
    let m = probe.to_world;
    let json = serde_json::json!({
        "projection": "equirect",
        "position": probe.position.to_array(),
        "to_world": [
            [m.x_axis.x, m.y_axis.x, m.z_axis.x],
            [m.x_axis.y, m.y_axis.y, m.z_axis.y],
            [m.x_axis.z, m.y_axis.z, m.z_axis.z],
        ],
    });
    let path = dir.join("environment.json");
    write_atomic(&path, |tmp| {
        std::fs::write(tmp, serde_json::to_string_pretty(&json).unwrap_or_default())
            .map_err(|source| Error::Io { path: path.clone(), source })
    })
}
