//! Camera calibration in OpenCV's own FileStorage files (YAML or XML), as OpenCV's calibration
//! sample and tools write them: `image_width`, `image_height`, `camera_matrix` (3×3) and
//! `distortion_coefficients` (k1, k2, p1, p2[, k3[, …]]).

use std::path::Path;

use opencv::core::{self, FileNode, FileStorage, FileStorage_Mode, Mat};
use opencv::prelude::*;

use deckland_flight::camera::Intrinsics;

#[derive(Debug, thiserror::Error)]
pub enum CalibrationError {
    #[error("{file}: cannot open: {reason}")]
    Open { file: String, reason: String },
    #[error("{file}: key {key}: {reason}")]
    Key {
        file: String,
        key: &'static str,
        reason: String,
    },
    #[error("{file}: cannot write: {reason}")]
    Write { file: String, reason: String },
}

fn node(fs: &FileStorage, file: &str, key: &'static str) -> Result<FileNode, CalibrationError> {
    let n = fs.get(key).map_err(|e| CalibrationError::Key {
        file: file.into(),
        key,
        reason: e.to_string(),
    })?;
    if n.is_none().unwrap_or(true) || n.empty().unwrap_or(true) {
        return Err(CalibrationError::Key {
            file: file.into(),
            key,
            reason: "missing".into(),
        });
    }
    Ok(n)
}

fn matrix(fs: &FileStorage, file: &str, key: &'static str) -> Result<Vec<f64>, CalibrationError> {
    let bad = |reason: String| CalibrationError::Key {
        file: file.into(),
        key,
        reason,
    };
    let m = node(fs, file, key)?.mat().map_err(|e| bad(e.to_string()))?;
    let mut f = Mat::default();
    m.convert_to(&mut f, core::CV_64F, 1.0, 0.0)
        .map_err(|e| bad(e.to_string()))?;
    let f = if f.is_continuous() {
        f
    } else {
        f.try_clone().map_err(|e| bad(e.to_string()))?
    };
    Ok(f.data_typed::<f64>()
        .map_err(|e| bad(e.to_string()))?
        .to_vec())
}

/// Reads a calibration file. Distortion models beyond (k1, k2, p1, p2, k3) are accepted only
/// when their extra coefficients are zero (the flight model has five).
pub fn read(path: &Path) -> Result<Intrinsics, CalibrationError> {
    let file = path.display().to_string();
    if !path.is_file() {
        return Err(CalibrationError::Open {
            file,
            reason: "no such file".into(),
        });
    }
    let fs = FileStorage::new_def(&file, FileStorage_Mode::READ as i32).map_err(|e| {
        CalibrationError::Open {
            file: file.clone(),
            reason: e.to_string(),
        }
    })?;
    if !fs.is_opened().unwrap_or(false) {
        return Err(CalibrationError::Open {
            file,
            reason: "not an OpenCV FileStorage file".into(),
        });
    }
    let int = |key: &'static str| -> Result<u32, CalibrationError> {
        let v = node(&fs, &file, key)?
            .to_i32()
            .map_err(|e| CalibrationError::Key {
                file: file.clone(),
                key,
                reason: e.to_string(),
            })?;
        u32::try_from(v)
            .ok()
            .filter(|v| *v > 0)
            .ok_or_else(|| CalibrationError::Key {
                file: file.clone(),
                key,
                reason: format!("{v}: must be positive"),
            })
    };
    let width = int("image_width")?;
    let height = int("image_height")?;
    let k = matrix(&fs, &file, "camera_matrix")?;
    let key_err = |key: &'static str, reason: String| CalibrationError::Key {
        file: file.clone(),
        key,
        reason,
    };
    if k.len() != 9 {
        return Err(key_err(
            "camera_matrix",
            format!("{} elements, expected a 3×3 matrix", k.len()),
        ));
    }
    let (fx, fy, cx, cy) = (k[0], k[4], k[2], k[5]);
    let finite = [fx, fy, cx, cy].iter().all(|v| v.is_finite());
    if !(finite && fx > 0.0 && fy > 0.0)
        || k[1] != 0.0
        || k[3] != 0.0
        || k[6] != 0.0
        || k[7] != 0.0
        || k[8] != 1.0
    {
        return Err(key_err(
            "camera_matrix",
            format!("{k:?}: expected [fx 0 cx; 0 fy cy; 0 0 1] with fx, fy > 0 (no skew)"),
        ));
    }
    let d = matrix(&fs, &file, "distortion_coefficients")?;
    if !matches!(d.len(), 4 | 5 | 8 | 12 | 14) {
        return Err(key_err(
            "distortion_coefficients",
            format!(
                "{} coefficients: OpenCV models have 4, 5, 8, 12 or 14",
                d.len()
            ),
        ));
    }
    if d.iter().any(|v| !v.is_finite()) {
        return Err(key_err(
            "distortion_coefficients",
            format!("{d:?}: must be finite"),
        ));
    }
    if d.iter().skip(5).any(|v| *v != 0.0) {
        return Err(key_err(
            "distortion_coefficients",
            format!(
                "{d:?}: the rational, thin-prism and tilt terms (beyond k3) are not supported; \
                 calibrate with the 5-coefficient model"
            ),
        ));
    }
    let mut distortion = [0.0; 5];
    for (o, v) in distortion.iter_mut().zip(&d) {
        *o = *v;
    }
    Ok(Intrinsics {
        width,
        height,
        fx,
        fy,
        cx,
        cy,
        distortion,
    })
}

/// Writes a calibration file as OpenCV's calibration sample does (YAML for `.yml`/`.yaml`, XML
/// for `.xml`).
pub fn write(path: &Path, i: &Intrinsics) -> Result<(), CalibrationError> {
    let file = path.display().to_string();
    let err = |e: opencv::Error| CalibrationError::Write {
        file: file.clone(),
        reason: e.to_string(),
    };
    let mut fs = FileStorage::new_def(&file, FileStorage_Mode::WRITE as i32).map_err(err)?;
    if !fs.is_opened().map_err(err)? {
        return Err(CalibrationError::Write {
            file,
            reason: "cannot open for writing".into(),
        });
    }
    fs.write_i32("image_width", i.width as i32).map_err(err)?;
    fs.write_i32("image_height", i.height as i32).map_err(err)?;
    let k = Mat::from_slice_2d(&[[i.fx, 0.0, i.cx], [0.0, i.fy, i.cy], [0.0, 0.0, 1.0]])
        .map_err(err)?;
    core::write_mat(&mut fs, "camera_matrix", &k).map_err(err)?;
    let d = Mat::from_slice_2d(&[i.distortion]).map_err(err)?;
    core::write_mat(&mut fs, "distortion_coefficients", &d).map_err(err)?;
    fs.release().map_err(err)?;
    Ok(())
}
