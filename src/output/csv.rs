//! Particle tables as CSV.
//!
//! Column order: position (`x`; `x,y`; `x,y,z` as the dimension has them), `rho`, velocity
//! (`vx`, ...), `p`, `e`, `m`, `h`, every other scalar field by name in snapshot order, then every
//! tensor as `NAME_xx,NAME_yy,NAME_zz,NAME_xy,NAME_yz,NAME_zx`. All six tensor components are
//! written whatever the dimension, because the out-of-plane ones are physical (in 1D uniaxial
//! strain the deviatoric stress has `s_yy = s_zz = -s_xx/2`).
//!
//! Numbers are written with `{:e}`, Rust's shortest representation that parses back to the
//! same `f64` (including `-0e0`, `inf`, `-inf` and `NaN`), so a file read back with
//! [`read_particles_csv`] reproduces the snapshot bit for bit.

use std::fmt::Write as _;
use std::io;
use std::path::{Path, PathBuf};

use super::{OutputError, Snapshot, TENSOR_COMPONENTS, write_atomic_with};

const AXES: [&str; 3] = ["x", "y", "z"];
const VELOCITY: [&str; 3] = ["vx", "vy", "vz"];

/// Where the values of one column come from.
#[derive(Clone, Copy)]
enum Source<'a> {
    Position(usize),
    Velocity(usize),
    Scalar(&'a [f64]),
    Tensor(&'a [[f64; 6]], usize),
}

impl Source<'_> {
    #[inline]
    fn value(&self, snap: &Snapshot, i: usize) -> f64 {
        match *self {
            Source::Position(k) => snap.x[i][k],
            Source::Velocity(k) => snap.v[i][k],
            Source::Scalar(values) => values[i],
            Source::Tensor(values, k) => values[i][k],
        }
    }
}

/// The columns in file order. Assumes a validated snapshot (the required scalars exist).
fn columns(snap: &Snapshot) -> Vec<(String, Source<'_>)> {
    let dim = snap.dim.min(3);
    let mut cols = Vec::with_capacity(2 * dim + snap.scalars.len() + 6 * snap.tensors.len());
    let scalar = |name: &str| snap.scalar(name).map(Source::Scalar);
    cols.extend((0..dim).map(|k| (AXES[k].to_string(), Source::Position(k))));
    if let Some(s) = scalar("rho") {
        cols.push(("rho".to_string(), s));
    }
    cols.extend((0..dim).map(|k| (VELOCITY[k].to_string(), Source::Velocity(k))));
    for name in ["p", "e", "m", "h"] {
        if let Some(s) = scalar(name) {
            cols.push((name.to_string(), s));
        }
    }
    for (name, values) in &snap.scalars {
        if !super::REQUIRED_SCALARS.contains(&name.as_str()) {
            cols.push((name.clone(), Source::Scalar(values)));
        }
    }
    for (name, values) in &snap.tensors {
        for (k, comp) in TENSOR_COMPONENTS.iter().enumerate() {
            cols.push((format!("{name}_{comp}"), Source::Tensor(values, k)));
        }
    }
    cols
}

/// The CSV header [`write_particles_csv`] writes for this snapshot, one name per column.
pub fn particle_columns(snap: &Snapshot) -> Vec<String> {
    columns(snap).into_iter().map(|(name, _)| name).collect()
}

pub use csph_runtime::output::{csv_text, record_writer};

fn write_table(path: &Path, snap: &Snapshot, order: Option<&[usize]>) -> Result<(), OutputError> {
    snap.validate(path)?;
    let cols = columns(snap);
    write_atomic_with(path, |w| {
        let mut out = record_writer(w);
        out.write_record(cols.iter().map(|(name, _)| name.as_bytes()))?;
        let mut field = String::new();
        let mut row = |i: usize| -> io::Result<()> {
            for (_, source) in &cols {
                field.clear();
                write!(field, "{:e}", source.value(snap, i)).map_err(io::Error::other)?;
                out.write_field(&field)?;
            }
            Ok(out.write_record(std::iter::empty::<&[u8]>())?)
        };
        match order {
            Some(order) => order.iter().try_for_each(|&i| row(i))?,
            None => (0..snap.n_particles()).try_for_each(&mut row)?,
        }
        out.flush()
    })
}

/// Writes one row per particle, in store order, atomically (see the module docs for the
/// columns). Fails with [`OutputError::InvalidSnapshot`] if the snapshot is inconsistent.
pub fn write_particles_csv(path: impl AsRef<Path>, snap: &Snapshot) -> Result<(), OutputError> {
    write_table(path.as_ref(), snap, None)
}

/// Writes the same columns as [`write_particles_csv`] with rows sorted by increasing `x`
/// (ties keep store order; a NaN `x` sorts last). Meant for 1D profiles; in 2D and 3D it still
/// sorts by the `x` coordinate only.
pub fn write_profile_csv(path: impl AsRef<Path>, snap: &Snapshot) -> Result<(), OutputError> {
    let mut order: Vec<usize> = (0..snap.n_particles()).collect();
    // Validate before indexing `x` through the order (validate is repeated inside, cheaply).
    snap.validate(path.as_ref())?;
    order.sort_by(|&a, &b| {
        let (xa, xb) = (snap.x[a][0], snap.x[b][0]);
        // NaN last, otherwise numeric order (total_cmp alone would put -NaN first).
        xa.is_nan().cmp(&xb.is_nan()).then(xa.total_cmp(&xb))
    });
    write_table(path.as_ref(), snap, Some(&order))
}

/// Reads a table written by [`write_particles_csv`] (or any comma-separated file with one
/// header line and numeric rows): the column names and the rows. Blank lines are skipped; a
/// row of the wrong width or a value that is not a number is an [`OutputError::Parse`] naming
/// the line and the column.
pub fn read_particles_csv(path: impl AsRef<Path>) -> Result<(Vec<String>, Vec<Vec<f64>>), OutputError> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|e| OutputError::io("reading", path, e))?;
    let parse_err = |line: usize, reason: String| OutputError::Parse {
        path: PathBuf::from(path),
        line,
        reason,
    };
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(k, l)| (k + 1, l.trim_end_matches('\r')))
        .filter(|(_, l)| !l.trim().is_empty());
    let (_, header_line) = lines
        .next()
        .ok_or_else(|| parse_err(0, "the file is empty; expected a header line".into()))?;
    let header: Vec<String> = header_line.split(',').map(|s| s.trim().to_string()).collect();
    let mut rows = Vec::new();
    for (line_no, line) in lines {
        let mut row = Vec::with_capacity(header.len());
        for (k, field) in line.split(',').enumerate() {
            let name = header
                .get(k)
                .ok_or_else(|| parse_err(line_no, format!("more than the {} columns of the header", header.len())))?;
            let value = field.trim().parse::<f64>().map_err(|e| {
                parse_err(
                    line_no,
                    format!("column '{name}': '{}' is not a number ({e})", field.trim()),
                )
            })?;
            row.push(value);
        }
        if row.len() != header.len() {
            return Err(parse_err(
                line_no,
                format!("{} values but the header has {} columns", row.len(), header.len()),
            ));
        }
        rows.push(row);
    }
    Ok((header, rows))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::{test_dir, test_snapshot};

    fn column<'a>(header: &[String], rows: &'a [Vec<f64>], name: &str) -> Vec<f64> {
        let k = header
            .iter()
            .position(|h| h == name)
            .unwrap_or_else(|| panic!("column {name} missing from {header:?}"));
        rows.iter().map(|r: &'a Vec<f64>| r[k]).collect()
    }

    #[test]
    fn header_order_follows_the_dimension() {
        let expected_1d = "x,rho,vx,p,e,m,h,cell,stress_xx,stress_yy,stress_zz,stress_xy,stress_yz,stress_zx";
        assert_eq!(particle_columns(&test_snapshot(1, 3)).join(","), expected_1d);
        let cols_2d = particle_columns(&test_snapshot(2, 3)).join(",");
        assert!(cols_2d.starts_with("x,y,rho,vx,vy,p,e,m,h,cell,"), "{cols_2d}");
        let cols_3d = particle_columns(&test_snapshot(3, 3)).join(",");
        assert!(cols_3d.starts_with("x,y,z,rho,vx,vy,vz,p,e,m,h,cell,"), "{cols_3d}");
    }

    #[test]
    fn values_round_trip_bit_for_bit() {
        // Tolerance: none. `{:e}` is the shortest round-trip form, so every bit must survive,
        // including the sign of -0.0, subnormal-adjacent values and non-finite values.
        let dir = test_dir("csv_roundtrip");
        let mut snap = test_snapshot(3, 17);
        let specials = [
            -0.0,
            f64::MIN_POSITIVE,
            5e-324,
            f64::MAX,
            f64::INFINITY,
            f64::NEG_INFINITY,
            0.1 + 0.2,
            1.0 / 3.0,
        ];
        for (i, &s) in specials.iter().enumerate() {
            snap.scalars[1].1[i] = s;
        }
        snap.scalars[2].1[0] = f64::NAN;
        let path = dir.join("particles.csv");
        write_particles_csv(&path, &snap).expect("write");
        let (header, rows) = read_particles_csv(&path).expect("read");
        assert_eq!(header, particle_columns(&snap));
        assert_eq!(rows.len(), 17);
        for (name, values) in &snap.scalars {
            let back = column(&header, &rows, name);
            for (a, b) in values.iter().zip(&back) {
                assert!(
                    a.to_bits() == b.to_bits() || (a.is_nan() && b.is_nan()),
                    "{name}: wrote {a:e}, read {b:e}"
                );
            }
        }
        for (k, axis) in ["x", "y", "z"].iter().enumerate() {
            let back = column(&header, &rows, axis);
            for (p, b) in snap.x.iter().zip(&back) {
                assert_eq!(p[k].to_bits(), b.to_bits(), "{axis}");
            }
            let back = column(&header, &rows, &format!("v{axis}"));
            for (u, b) in snap.v.iter().zip(&back) {
                assert_eq!(u[k].to_bits(), b.to_bits(), "v{axis}");
            }
        }
        let back = column(&header, &rows, "stress_zx");
        for (t, b) in snap.tensors[0].1.iter().zip(&back) {
            assert_eq!(t[5].to_bits(), b.to_bits(), "stress_zx");
        }
    }

    #[test]
    fn profile_is_sorted_by_x_and_keeps_rows_together() {
        let dir = test_dir("csv_profile");
        let snap = test_snapshot(1, 10);
        let path = dir.join("profile.csv");
        write_profile_csv(&path, &snap).expect("write");
        let (header, rows) = read_particles_csv(&path).expect("read");
        let xs = column(&header, &rows, "x");
        assert!(xs.windows(2).all(|w| w[0] <= w[1]), "not sorted: {xs:?}");
        // Each row must still belong to one particle: find it by x (all x distinct here) and
        // compare its density exactly.
        let rho_back = column(&header, &rows, "rho");
        let rho = snap.scalar("rho").expect("rho");
        for (x, r) in xs.iter().zip(&rho_back) {
            let i = snap.x.iter().position(|p| p[0] == *x).expect("x present");
            assert_eq!(rho[i], *r);
        }
    }

    #[test]
    fn inconsistent_snapshot_and_bad_file_are_errors_naming_the_path() {
        let dir = test_dir("csv_errors");
        let mut snap = test_snapshot(2, 5);
        snap.v.pop();
        let path = dir.join("bad.csv");
        let msg = write_particles_csv(&path, &snap).expect_err("v too short").to_string();
        assert!(msg.contains("bad.csv") && msg.contains("v has 4"), "{msg}");
        assert!(!path.exists(), "no file may appear for a rejected snapshot");

        let text_path = dir.join("text.csv");
        std::fs::write(&text_path, "x,rho\n1e0,2e0\n3e0,abc\n").expect("write text");
        let msg = read_particles_csv(&text_path)
            .expect_err("abc is not a number")
            .to_string();
        assert!(
            msg.contains("line 3") && msg.contains("'rho'") && msg.contains("text.csv"),
            "{msg}"
        );
        std::fs::write(&text_path, "x,rho\n1e0\n").expect("write text");
        let msg = read_particles_csv(&text_path).expect_err("short row").to_string();
        assert!(msg.contains("line 2") && msg.contains("1 values"), "{msg}");
    }
}
