//! The subset of YAML that Kalibr / EuRoC / TUM-VI `sensor.yaml` files use:
//! `key: value` lines, one level of nesting by indentation (`T_BS:` then
//! `data: [...]`, read as `T_BS.data`), flow lists that may span lines,
//! `#` comments, and the `%YAML:1.0` / `---` preamble of OpenCV files.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::error::{DatasetError, Result};

/// A parsed `sensor.yaml`: the raw value text of every (dotted) key.
#[derive(Debug, Clone)]
pub struct SensorYaml {
    path: PathBuf,
    values: BTreeMap<String, String>,
}

fn strip_comment(line: &str) -> &str {
    match line.find('#') {
        Some(i) => &line[..i],
        None => line,
    }
}

impl SensorYaml {
    /// Reads and parses `path`.
    pub fn read(path: &Path) -> Result<Self> {
        if !path.is_file() {
            return Err(DatasetError::missing(path, "sensor calibration"));
        }
        let text = std::fs::read_to_string(path).map_err(DatasetError::io(path))?;
        Self::parse(path, &text)
    }

    /// Parses `text` (read from `path`, which errors name).
    pub fn parse(path: &Path, text: &str) -> Result<Self> {
        let mut values = BTreeMap::new();
        let mut parents: Vec<(usize, String)> = Vec::new();
        let mut open: Option<(String, String)> = None;
        for (n, raw) in text.lines().enumerate() {
            let line = strip_comment(raw);
            if let Some((key, acc)) = open.as_mut() {
                acc.push(' ');
                acc.push_str(line.trim());
                if line.contains(']') {
                    values.insert(std::mem::take(key), std::mem::take(acc));
                    open = None;
                }
                continue;
            }
            let trimmed = line.trim();
            if trimmed.is_empty() || trimmed.starts_with('%') || trimmed == "---" {
                continue;
            }
            let indent = line.len() - line.trim_start().len();
            let Some((key, value)) = trimmed.split_once(':') else {
                return Err(DatasetError::row(
                    path,
                    n + 1,
                    format!("expected `key: value`, got `{trimmed}`"),
                ));
            };
            while parents.last().is_some_and(|(i, _)| *i >= indent) {
                parents.pop();
            }
            let full = parents
                .iter()
                .map(|(_, k)| k.as_str())
                .chain([key.trim()])
                .collect::<Vec<_>>()
                .join(".");
            // An OpenCV type tag (`!!opencv-matrix`) is not a value.
            let value = value.trim().trim_start_matches("!!opencv-matrix").trim();
            if value.is_empty() {
                parents.push((indent, key.trim().to_string()));
            } else if value.starts_with('[') && !value.contains(']') {
                open = Some((full, value.to_string()));
            } else {
                values.insert(full, value.to_string());
            }
        }
        if let Some((key, _)) = open {
            return Err(DatasetError::field(path, &key, "list not closed with `]`"));
        }
        Ok(Self {
            path: path.to_path_buf(),
            values,
        })
    }

    /// The file read.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The raw text of `key`, if present.
    pub fn get(&self, key: &str) -> Option<&str> {
        self.values
            .get(key)
            .map(|s| s.trim_matches(|c| c == '"' || c == '\''))
    }

    /// A required string value.
    pub fn str(&self, key: &str) -> Result<&str> {
        self.get(key)
            .ok_or_else(|| DatasetError::field(&self.path, key, "missing"))
    }

    /// A required finite number.
    pub fn f64(&self, key: &str) -> Result<f64> {
        let v = self.str(key)?;
        v.parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| {
                DatasetError::field(&self.path, key, format!("not a finite number: `{v}`"))
            })
    }

    /// An optional finite number (`None` when absent).
    pub fn f64_opt(&self, key: &str) -> Result<Option<f64>> {
        match self.get(key) {
            None => Ok(None),
            Some(_) => self.f64(key).map(Some),
        }
    }

    /// A required flow list of `n` finite numbers (`n = None`: any length).
    pub fn list(&self, key: &str, n: Option<usize>) -> Result<Vec<f64>> {
        let v = self.str(key)?;
        let inner = v
            .strip_prefix('[')
            .and_then(|s| s.strip_suffix(']'))
            .ok_or_else(|| DatasetError::field(&self.path, key, format!("not a list: `{v}`")))?;
        let items: Vec<f64> = inner
            .split(',')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .map(|s| {
                s.parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| {
                        DatasetError::field(&self.path, key, format!("not a finite number: `{s}`"))
                    })
            })
            .collect::<Result<_>>()?;
        if let Some(n) = n
            && items.len() != n
        {
            return Err(DatasetError::field(
                &self.path,
                key,
                format!("expected {n} numbers, got {}", items.len()),
            ));
        }
        Ok(items)
    }

    /// The 4x4 `T_BS` (row-major `T_BS.data`), identity when the file has none.
    pub fn t_bs(&self) -> Result<nalgebra::Isometry3<f64>> {
        if self.get("T_BS.data").is_none() {
            return Ok(nalgebra::Isometry3::identity());
        }
        let d = self.list("T_BS.data", Some(16))?;
        let m = nalgebra::Matrix4::from_row_slice(&d);
        let r: nalgebra::Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into_owned();
        let orthonormal = (r.transpose() * r - nalgebra::Matrix3::identity()).norm() < 1e-3
            && r.determinant() > 0.0;
        let last_row = nalgebra::RowVector4::new(0.0, 0.0, 0.0, 1.0);
        if !orthonormal || (m.row(3) - last_row).norm() > 1e-9 {
            return Err(DatasetError::field(
                &self.path,
                "T_BS.data",
                "not a rigid transform (rotation not orthonormal or last row not 0 0 0 1)",
            ));
        }
        // The conversion the simulator's `imu_from_cam_isometry` uses, so
        // an exported extrinsic reads back as the same bits.
        Ok(nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]),
            nalgebra::UnitQuaternion::from_matrix(&r),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const CAM: &str = "%YAML:1.0\n#Default camera sensor yaml file\nsensor_type: camera\ncomment: VI-Sensor cam0 (MT9M034)\n\n# Sensor extrinsics wrt. the body-frame.\nT_BS:\n  cols: 4\n  rows: 4\n  data: [0.0148655429818, -0.999880929698, 0.00414029679422, -0.0216401454975,\n         0.999557249008, 0.0149672133247, 0.025715529948, -0.064676986768,\n        -0.0257744366974, 0.00375618835797, 0.999660727178, 0.00981073058949,\n         0.0, 0.0, 0.0, 1.0]\n\n# Camera specific definitions.\nrate_hz: 20\nresolution: [752, 480]\ncamera_model: pinhole\nintrinsics: [458.654, 457.296, 367.215, 248.375] #fu, fv, cu, cv\ndistortion_model: radial-tangential\ndistortion_coefficients: [-0.28340811, 0.07395907, 0.00019359, 1.76187114e-05]\n";

    #[test]
    fn reads_a_euroc_camera_yaml() {
        let y = SensorYaml::parse(Path::new("cam0/sensor.yaml"), CAM).unwrap();
        assert_eq!(y.str("camera_model").unwrap(), "pinhole");
        assert_eq!(y.list("intrinsics", Some(4)).unwrap()[3], 248.375);
        assert_eq!(y.f64("rate_hz").unwrap(), 20.0);
        let t = y.t_bs().unwrap();
        assert!((t.translation.vector.x + 0.0216401454975).abs() < 1e-12);
        let e = y.list("resolution", Some(3)).unwrap_err().to_string();
        assert_eq!(e, "cam0/sensor.yaml: resolution: expected 3 numbers, got 2");
        let e = y.f64("gyroscope_noise_density").unwrap_err().to_string();
        assert_eq!(e, "cam0/sensor.yaml: gyroscope_noise_density: missing");
    }
}
