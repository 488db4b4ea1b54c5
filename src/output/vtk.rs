//! VTK XML `UnstructuredGrid` files (`.vtu`) and `.pvd` time-series indexes for ParaView.
//!
//! Layout of a `.vtu` written here (VTK XML file formats, VTK User's Guide, "VTK File
//! Formats"): one `Piece` with `NumberOfPoints = NumberOfCells = N`; `Points` as a 3-component
//! `Float64` array; one `VTK_VERTEX` cell (type 1) per particle; `PointData` with every scalar
//! field, `velocity` as a 3-vector and every tensor as a 9-component (full, row-major) or
//! 6-component (symmetric, VTK order XX,YY,ZZ,XY,YZ,XZ) array. `FieldData` carries `TimeValue`
//! (which ParaView shows as the time) and `Step`.
//!
//! Arrays are `format="binary"`: inline base64 of a little-endian `UInt64` byte count followed
//! by the raw little-endian values, encoded as one continuous base64 stream (what VTK's own
//! writer produces for uncompressed binary data with `header_type="UInt64"`). Base64 costs a
//! third more than raw bytes but keeps the file valid XML; ASCII would cost about three times.

use std::fmt::Write as _;
use std::io::{self, Write};
use std::path::{Component, Path, PathBuf};

use base64::Engine as _;
use base64::engine::general_purpose::STANDARD as BASE64_STANDARD;

use super::{OutputError, Snapshot, write_atomic, write_atomic_with};

/// How tensors appear in the `.vtu` point data.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum TensorLayout {
    /// 9 components, row-major `xx,xy,xz,yx,yy,yz,zx,zy,zz`: every VTK/ParaView version
    /// treats this as a tensor.
    #[default]
    Full9,
    /// 6 components `xx,yy,zz,xy,yz,xz`: VTK 9 / ParaView 5.10+ read this as a symmetric
    /// tensor; a third smaller.
    Symmetric6,
}

/// Options for [`write_vtu_with`].
#[derive(Clone, Copy, Debug, Default)]
pub struct VtuOptions {
    /// How tensors are laid out.
    pub tensor_layout: TensorLayout,
}

/// Writes the snapshot as a `.vtu` file, atomically, with default options (tensors as 9
/// components). Fails with [`OutputError::InvalidSnapshot`] if the snapshot is inconsistent.
pub fn write_vtu(path: impl AsRef<Path>, snap: &Snapshot) -> Result<(), OutputError> {
    write_vtu_with(path, snap, &VtuOptions::default())
}

/// Writes the snapshot as a `.vtu` file, atomically, with the given options.
pub fn write_vtu_with(path: impl AsRef<Path>, snap: &Snapshot, options: &VtuOptions) -> Result<(), OutputError> {
    let path = path.as_ref();
    snap.validate(path)?;
    write_atomic_with(path, |w| write_vtu_body(w, snap, options))
}

fn write_vtu_body(w: &mut impl Write, snap: &Snapshot, options: &VtuOptions) -> io::Result<()> {
    let n = snap.n_particles();
    w.write_all(b"<?xml version=\"1.0\"?>\n")?;
    w.write_all(
        b"<VTKFile type=\"UnstructuredGrid\" version=\"1.0\" byte_order=\"LittleEndian\" \
          header_type=\"UInt64\">\n  <UnstructuredGrid>\n",
    )?;
    writeln!(w, "    <FieldData>")?;
    writeln!(
        w,
        "      <DataArray type=\"Float64\" Name=\"TimeValue\" NumberOfTuples=\"1\" \
         format=\"ascii\">{:e}</DataArray>",
        snap.time
    )?;
    writeln!(
        w,
        "      <DataArray type=\"UInt64\" Name=\"Step\" NumberOfTuples=\"1\" \
         format=\"ascii\">{}</DataArray>",
        snap.step
    )?;
    writeln!(w, "    </FieldData>")?;
    writeln!(w, "    <Piece NumberOfPoints=\"{n}\" NumberOfCells=\"{n}\">")?;

    writeln!(w, "      <Points>")?;
    f64_array(w, "Points", 3, n, snap.x.iter().flatten().copied())?;
    writeln!(w, "      </Points>")?;

    writeln!(w, "      <Cells>")?;
    binary_array(w, "Int64", "connectivity", 1, 8 * n, |b| {
        (0..n as i64).try_for_each(|i| b.write_all(&i.to_le_bytes()))
    })?;
    binary_array(w, "Int64", "offsets", 1, 8 * n, |b| {
        (1..=n as i64).try_for_each(|i| b.write_all(&i.to_le_bytes()))
    })?;
    const VTK_VERTEX: u8 = 1;
    binary_array(w, "UInt8", "types", 1, n, |b| {
        (0..n).try_for_each(|_| b.write_all(&[VTK_VERTEX]))
    })?;
    writeln!(w, "      </Cells>")?;

    write!(w, "      <PointData Scalars=\"rho\" Vectors=\"velocity\"")?;
    if let Some((name, _)) = snap.tensors.first() {
        write!(w, " Tensors=\"{name}\"")?;
    }
    writeln!(w, ">")?;
    for (name, values) in &snap.scalars {
        f64_array(w, name, 1, n, values.iter().copied())?;
    }
    f64_array(w, "velocity", 3, n, snap.v.iter().flatten().copied())?;
    for (name, values) in &snap.tensors {
        match options.tensor_layout {
            TensorLayout::Full9 => f64_array(
                w,
                name,
                9,
                n,
                values
                    .iter()
                    .flat_map(|&[xx, yy, zz, xy, yz, zx]| [xx, xy, zx, xy, yy, yz, zx, yz, zz]),
            )?,
            TensorLayout::Symmetric6 => f64_array(w, name, 6, n, values.iter().flatten().copied())?,
        }
    }
    writeln!(w, "      </PointData>")?;
    writeln!(w, "    </Piece>\n  </UnstructuredGrid>\n</VTKFile>")?;
    Ok(())
}

/// One `Float64` array of `n` tuples of `components` values.
fn f64_array(
    w: &mut impl Write,
    name: &str,
    components: usize,
    n: usize,
    values: impl Iterator<Item = f64>,
) -> io::Result<()> {
    binary_array(w, "Float64", name, components, 8 * components * n, |b| {
        values.into_iter().try_for_each(|v| b.write_all(&v.to_le_bytes()))
    })
}

/// The streaming base64 encoder of the binary arrays: RFC 4648 standard alphabet with `=`
/// padding; bytes written in any split give the same text as one call.
type Base64Writer<'w, W> = base64::write::EncoderWriter<'static, base64::engine::GeneralPurpose, &'w mut W>;

/// One inline binary `DataArray`: the `UInt64` byte count, then the bytes `fill` writes, as one
/// base64 stream. `n_bytes` must equal what `fill` writes.
fn binary_array<W: Write>(
    w: &mut W,
    vtk_type: &str,
    name: &str,
    components: usize,
    n_bytes: usize,
    fill: impl FnOnce(&mut Base64Writer<'_, W>) -> io::Result<()>,
) -> io::Result<()> {
    write!(
        w,
        "        <DataArray type=\"{vtk_type}\" Name=\"{name}\" NumberOfComponents=\"{components}\" \
         format=\"binary\">"
    )?;
    let mut b64 = base64::write::EncoderWriter::new(&mut *w, &BASE64_STANDARD);
    b64.write_all(&(n_bytes as u64).to_le_bytes())?;
    fill(&mut b64)?;
    b64.finish()?;
    drop(b64);
    w.write_all(b"</DataArray>\n")
}

/// Base64 (RFC 4648, standard alphabet, `=` padding) of `bytes`.
pub fn base64_encode(bytes: &[u8]) -> String {
    BASE64_STANDARD.encode(bytes)
}

/// Decodes base64 text (standard alphabet, `=` padding; whitespace is ignored). For tests and
/// tools that read `.vtu` arrays back.
pub fn base64_decode(text: &str) -> Result<Vec<u8>, String> {
    let compact: Vec<u8> = text.bytes().filter(|c| !c.is_ascii_whitespace()).collect();
    BASE64_STANDARD.decode(compact).map_err(|e| format!("not base64: {e}"))
}

/// A `.pvd` collection: the list of `(time, .vtu file)` entries of one time series, rewritten
/// atomically after every addition so ParaView can open the series while the run goes on.
///
/// File names are stored relative to the folder of the `.pvd` file, so the output folder can be
/// moved or copied as a whole.
#[derive(Clone, Debug)]
pub struct PvdSeries {
    path: PathBuf,
    entries: Vec<(f64, String)>,
}

impl PvdSeries {
    /// An empty series that will be written to `path` (e.g. `out/particles.pvd`). Nothing is
    /// written until the first [`PvdSeries::add`].
    pub fn new(path: impl AsRef<Path>) -> Self {
        PvdSeries {
            path: path.as_ref().to_path_buf(),
            entries: Vec::new(),
        }
    }

    /// Reopens a series written earlier (e.g. when a run restarts from a checkpoint), or starts
    /// an empty one if `path` does not exist. Only files in the format [`PvdSeries`] writes
    /// are understood.
    pub fn load(path: impl AsRef<Path>) -> Result<Self, OutputError> {
        let path = path.as_ref();
        let mut series = PvdSeries::new(path);
        let text = match std::fs::read_to_string(path) {
            Ok(text) => text,
            Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(series),
            Err(e) => return Err(OutputError::io("reading", path, e)),
        };
        for (k, line) in text.lines().enumerate() {
            if !line.trim_start().starts_with("<DataSet") {
                continue;
            }
            let bad = |reason: String| OutputError::Parse {
                path: path.to_path_buf(),
                line: k + 1,
                reason,
            };
            let time =
                xml_attribute(line, "timestep").ok_or_else(|| bad("DataSet without a timestep attribute".into()))?;
            let time: f64 = time
                .parse()
                .map_err(|e| bad(format!("timestep '{time}' is not a number ({e})")))?;
            let file = xml_attribute(line, "file").ok_or_else(|| bad("DataSet without a file attribute".into()))?;
            series.entries.push((time, xml_unescape(file)));
        }
        Ok(series)
    }

    /// Adds `(time, file)` and rewrites the `.pvd` file atomically. `file` must lie in the
    /// folder of the `.pvd` file or below it, given either with that folder as prefix (as
    /// [`super::OutputDir::path`] makes it) or already relative to it. Adding a file that is
    /// already listed replaces its time instead of listing it twice.
    pub fn add(&mut self, time: f64, file: impl AsRef<Path>) -> Result<(), OutputError> {
        let relative = self.relative_name(file.as_ref())?;
        match self.entries.iter_mut().find(|(_, f)| *f == relative) {
            Some(entry) => entry.0 = time,
            None => self.entries.push((time, relative)),
        }
        self.write()
    }

    /// Keeps only the entries `(time, file)` for which `keep` holds (in memory: the file is
    /// rewritten at the next [`PvdSeries::add`] or [`PvdSeries::write`]).
    pub fn retain(&mut self, mut keep: impl FnMut(f64, &str) -> bool) {
        self.entries.retain(|(t, f)| keep(*t, f));
    }

    /// The entries so far: time and file name relative to the `.pvd` folder.
    pub fn entries(&self) -> &[(f64, String)] {
        &self.entries
    }

    /// Where the `.pvd` file is written.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Rewrites the `.pvd` file from the current entries, atomically.
    pub fn write(&self) -> Result<(), OutputError> {
        let mut text = String::with_capacity(200 + 80 * self.entries.len());
        text.push_str("<?xml version=\"1.0\"?>\n");
        text.push_str("<VTKFile type=\"Collection\" version=\"1.0\" byte_order=\"LittleEndian\">\n");
        text.push_str("  <Collection>\n");
        for (time, file) in &self.entries {
            // Writing into a String cannot fail.
            let _ = writeln!(
                text,
                "    <DataSet timestep=\"{time:e}\" group=\"\" part=\"0\" file=\"{}\"/>",
                xml_escape(file)
            );
        }
        text.push_str("  </Collection>\n</VTKFile>\n");
        write_atomic(&self.path, text.as_bytes())
    }

    fn relative_name(&self, file: &Path) -> Result<String, OutputError> {
        let base = self.path.parent().unwrap_or(Path::new(""));
        let relative = match file.strip_prefix(base) {
            Ok(rest) if !base.as_os_str().is_empty() => rest,
            _ if file.is_relative() => file,
            _ => {
                return Err(OutputError::InvalidPath {
                    path: file.to_path_buf(),
                    reason: format!(
                        "'{}' is not inside the folder '{}' of the .pvd file",
                        file.display(),
                        base.display()
                    ),
                });
            }
        };
        let mut name = String::new();
        for part in relative.components() {
            match part {
                Component::Normal(s) => {
                    if !name.is_empty() {
                        name.push('/');
                    }
                    name.push_str(&s.to_string_lossy());
                }
                Component::CurDir => {}
                _ => {
                    return Err(OutputError::InvalidPath {
                        path: file.to_path_buf(),
                        reason: format!("'{}' leaves the folder of the .pvd file", file.display()),
                    });
                }
            }
        }
        if name.is_empty() {
            return Err(OutputError::NoFileName {
                path: file.to_path_buf(),
            });
        }
        Ok(name)
    }
}

/// Escapes the five XML special characters for use inside a double-quoted attribute.
fn xml_escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&apos;"),
            _ => out.push(c),
        }
    }
    out
}

fn xml_unescape(s: &str) -> String {
    s.replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&apos;", "'")
        .replace("&amp;", "&")
}

/// The value of `name="..."` in one XML tag line.
fn xml_attribute<'a>(line: &'a str, name: &str) -> Option<&'a str> {
    let key = format!(" {name}=\"");
    let start = line.find(&key)? + key.len();
    let len = line[start..].find('"')?;
    Some(&line[start..start + len])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::output::{test_dir, test_snapshot};

    /// The text between the opening tag of the DataArray called `name` and its closing tag.
    fn array_text<'a>(xml: &'a str, name: &str) -> &'a str {
        let key = format!("Name=\"{name}\"");
        let at = xml.find(&key).unwrap_or_else(|| panic!("no array {name}"));
        let open_end = at + xml[at..].find('>').expect("tag end") + 1;
        let close = open_end + xml[open_end..].find("</DataArray>").expect("close tag");
        &xml[open_end..close]
    }

    /// Decodes one inline binary array: checks the UInt64 byte-count header, returns the f64s.
    fn decode_f64(xml: &str, name: &str) -> Vec<f64> {
        let bytes = base64_decode(array_text(xml, name)).expect("valid base64");
        let (header, data) = bytes.split_at(8);
        let count = u64::from_le_bytes(header.try_into().expect("8 bytes"));
        assert_eq!(count as usize, data.len(), "byte-count header of {name}");
        data.chunks_exact(8)
            .map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))
            .collect()
    }

    #[test]
    fn base64_matches_rfc4648_vectors() {
        // The test vectors of RFC 4648 section 10; exact.
        let cases = [
            ("", ""),
            ("f", "Zg=="),
            ("fo", "Zm8="),
            ("foo", "Zm9v"),
            ("foob", "Zm9vYg=="),
            ("fooba", "Zm9vYmE="),
            ("foobar", "Zm9vYmFy"),
        ];
        for (plain, encoded) in cases {
            assert_eq!(base64_encode(plain.as_bytes()), encoded);
            assert_eq!(base64_decode(encoded).expect("decode"), plain.as_bytes());
        }
        assert!(base64_decode("Zm9").is_err());
        assert!(base64_decode("Z=9v").is_err());
    }

    #[test]
    fn streaming_encoder_is_independent_of_how_bytes_are_split() {
        let data: Vec<u8> = (0..=255u8).cycle().take(10_007).collect();
        let whole = base64_encode(&data);
        let mut out = Vec::new();
        let mut enc: Base64Writer<'_, Vec<u8>> = base64::write::EncoderWriter::new(&mut out, &BASE64_STANDARD);
        for piece in data.chunks(5).flat_map(|c| c.chunks(c.len().div_ceil(2))) {
            enc.write_all(piece).expect("vec write");
        }
        enc.finish().expect("vec write");
        drop(enc);
        assert_eq!(String::from_utf8(out).expect("ascii"), whole);
    }

    #[test]
    fn vtu_header_names_and_data_read_back() {
        let dir = test_dir("vtu");
        let snap = test_snapshot(2, 11);
        let path = dir.join("step.vtu");
        write_vtu(&path, &snap).expect("write vtu");
        let xml = std::fs::read_to_string(&path).expect("read back");
        assert!(xml.contains("<Piece NumberOfPoints=\"11\" NumberOfCells=\"11\">"));
        for name in [
            "Points",
            "connectivity",
            "offsets",
            "types",
            "rho",
            "p",
            "e",
            "m",
            "h",
            "cell",
            "velocity",
            "stress",
        ] {
            assert!(xml.contains(&format!("Name=\"{name}\"")), "array {name} missing");
        }
        // Exact: binary Float64 data must come back bit for bit.
        let rho = decode_f64(&xml, "rho");
        assert_eq!(rho, snap.scalar("rho").expect("rho"));
        let points = decode_f64(&xml, "Points");
        let expected: Vec<f64> = snap.x.iter().flatten().copied().collect();
        assert_eq!(points, expected);
        let stress = decode_f64(&xml, "stress");
        assert_eq!(stress.len(), 9 * 11);
        let t = snap.tensors[0].1[7];
        // Row-major full tensor of particle 7: xx,xy,xz / yx,yy,yz / zx,zy,zz.
        assert_eq!(&stress[63..72], &[t[0], t[3], t[5], t[3], t[1], t[4], t[5], t[4], t[2]]);
        let types = base64_decode(array_text(&xml, "types")).expect("types");
        assert_eq!(&types[8..], &[1u8; 11], "every cell is a VTK_VERTEX");
        assert!(xml.contains(">1.25e-1</DataArray>"), "TimeValue");
        assert!(xml.contains("<PointData Scalars=\"rho\" Vectors=\"velocity\" Tensors=\"stress\">"));
    }

    #[test]
    fn empty_snapshot_gives_a_valid_empty_grid() {
        let dir = test_dir("vtu_empty");
        let path = dir.join("empty.vtu");
        write_vtu(&path, &test_snapshot(3, 0)).expect("write");
        let xml = std::fs::read_to_string(&path).expect("read");
        assert!(xml.contains("NumberOfPoints=\"0\""));
        assert!(decode_f64(&xml, "rho").is_empty());
    }

    #[test]
    fn vtu_symmetric_layout_keeps_six_components() {
        let dir = test_dir("vtu6");
        let snap = test_snapshot(3, 4);
        let path = dir.join("s.vtu");
        let options = VtuOptions {
            tensor_layout: TensorLayout::Symmetric6,
        };
        write_vtu_with(&path, &snap, &options).expect("write");
        let xml = std::fs::read_to_string(&path).expect("read");
        let stress = decode_f64(&xml, "stress");
        let expected: Vec<f64> = snap.tensors[0].1.iter().flatten().copied().collect();
        assert_eq!(stress, expected);
        assert!(xml.contains("Name=\"stress\" NumberOfComponents=\"6\""));
    }

    #[test]
    fn pvd_lists_relative_names_and_reloads() {
        let dir = test_dir("pvd");
        let pvd_path = dir.join("particles.pvd");
        let mut series = PvdSeries::new(&pvd_path);
        series.add(0.0, dir.join("step_0.vtu")).expect("add absolute");
        series.add(0.5, "sub/step_1.vtu").expect("add relative");
        series.add(0.25, dir.join("step_0.vtu")).expect("re-add");
        let text = std::fs::read_to_string(&pvd_path).expect("read");
        assert!(text.contains("file=\"step_0.vtu\""), "{text}");
        assert!(text.contains("file=\"sub/step_1.vtu\""), "{text}");
        assert!(!text.contains(dir.to_str().expect("utf-8 temp dir")));
        assert_eq!(text.matches("<DataSet").count(), 2, "re-adding must not duplicate");

        let reloaded = PvdSeries::load(&pvd_path).expect("load");
        assert_eq!(
            reloaded.entries(),
            &[(0.25, "step_0.vtu".to_string()), (0.5, "sub/step_1.vtu".to_string())]
        );
        assert!(series.add(1.0, "../escape.vtu").is_err());
    }
}
