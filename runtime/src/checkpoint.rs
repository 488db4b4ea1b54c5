//! Checkpoint files: the whole run state at a step boundary, in one format for every driver
//! and decomposition, laid out so that a rank reads only the particles it needs.
//!
//! A file is a head — [`CheckpointMeta`]: format version, scene fingerprint, driver,
//! decomposition, the coordinator's state, and an index of the cells' particle blocks
//! ([`BlockIndex`]: count, bounding box, lengths, CRC-32s) — then the head's own CRC-32 (4
//! bytes, little-endian), then one block per cell: its [`ParticleBatch`], in store order, and
//! the runtime's [`CellLists`] of the cell (its pair lists and halos: a resume on the same
//! cells needs no rebuild, so checkpointing does not change a number). A flipped
//! bit anywhere is refused on reading (the head when the file is opened, a block when it is
//! read), naming the file and the part. [`CheckpointFile::open`] decodes the head alone;
//! [`CheckpointFile::cell`] then seeks to one block. A resume on the same cells reads on each
//! rank the blocks of the cells placed there; one on other cells streams the blocks one at
//! a time and keeps the particles of its own new cells, so no process ever holds the whole
//! state (only, for the `counts` placement, every particle's position).

use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use csph_physics::Vector;
use csph_physics::stepper::BuildState;
use csph_physics::store::Particles;
use serde::{Deserialize, Serialize};

use crate::config::DecompositionConfig;
use crate::emulate::Emulation;
use crate::error::CheckpointError;
use crate::message::{CellLists, CoordinatorState, ParticleBatch};
use crate::output::write_atomic_with;

/// Which driver wrote a checkpoint (any driver reads any: a resume re-decomposes).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum CheckpointDriver {
    /// The single-cell driver: one cell, with its stepper's state
    /// ([`Checkpoint::stepper`]).
    SingleCell,
    /// The runtime: one block per cell, in the cells' store orders.
    Runtime,
}

/// What opens a checkpoint file, read without the rest (whatever the dimension): enough to
/// choose how to resume.
#[derive(Clone, Debug)]
pub struct CheckpointHeader {
    /// Format version.
    pub version: u32,
    /// Scene fingerprint.
    pub scene: u64,
    /// The driver that wrote it.
    pub driver: CheckpointDriver,
    /// Its decomposition (cells, threads, ...).
    pub config: DecompositionConfig,
    /// The emulated ranks it ran on, if any.
    pub emulation: Option<Emulation>,
}

/// Where one cell's particles are in the file, and what they span.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BlockIndex<const D: usize> {
    /// Particles.
    pub particles: u64,
    /// Encoded length, bytes.
    pub bytes: u64,
    /// Smallest position, per axis (infinite for none).
    pub lo: Vector<D>,
    /// Largest position, per axis.
    pub hi: Vector<D>,
    /// CRC-32 of the encoded block.
    pub crc: u32,
    /// Encoded length of the cell's lists after its particles, bytes (0: none).
    pub list_bytes: u64,
    /// CRC-32 of the encoded lists.
    pub list_crc: u32,
}

/// A checkpoint without its particles: the head of the file.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CheckpointMeta<const D: usize> {
    /// Format version ([`crate::PROTOCOL_VERSION`]).
    pub version: u32,
    /// Fingerprint of the scene of the run that wrote it.
    pub scene: u64,
    /// The driver that wrote it.
    pub driver: CheckpointDriver,
    /// Decomposition parameters of the run.
    pub config: DecompositionConfig,
    /// The emulated ranks it ran on, if any (read with the head: a resume keeps them).
    pub emulation: Option<Emulation>,
    /// Coordinator state (time, step, generators, next command, histories, ...).
    pub state: CoordinatorState<D>,
    /// Each cell's pair-list rebuild count.
    pub rebuilds: Vec<u64>,
    /// The single-cell driver's stepper state.
    pub stepper: Option<BuildState<D>>,
    /// Each cell's block.
    pub blocks: Vec<BlockIndex<D>>,
}

/// The whole run state at a step boundary, in memory.
#[derive(Clone, Debug)]
pub struct Checkpoint<const D: usize> {
    /// Format version ([`crate::PROTOCOL_VERSION`]).
    pub version: u32,
    /// Fingerprint of the scene of the run that wrote it (the `scene_fingerprint` of
    /// [`crate::run_distributed`]): a resume compares it with the scene it is given.
    pub scene: u64,
    /// The driver that wrote it.
    pub driver: CheckpointDriver,
    /// Decomposition parameters of the run.
    pub config: DecompositionConfig,
    /// Coordinator state (time, step, generators, next command, ...).
    pub state: CoordinatorState<D>,
    /// Each cell's particles, in store order.
    pub cells: Vec<ParticleBatch<D>>,
    /// Each cell's lists (the runtime's; `None` for the single-cell driver, which keeps
    /// [`Checkpoint::stepper`]).
    pub lists: Vec<Option<CellLists<D>>>,
    /// Each cell's pair-list rebuild count.
    pub rebuilds: Vec<u64>,
    /// The single-cell driver's stepper state (its last pair-list build): a checkpoint of
    /// that driver holds one cell, and continues bitwise from it; `None` for the runtime's.
    pub stepper: Option<BuildState<D>>,
}

fn config() -> bincode::config::Configuration {
    bincode::config::standard()
}

impl<const D: usize> Checkpoint<D> {
    /// Reads a whole checkpoint file; an error says in words what is wrong with it.
    pub fn read(path: &Path) -> Result<Self, CheckpointError> {
        CheckpointFile::open(path)?.load_all()
    }

    /// Writes it atomically (temporary file, fsync, rename): a crash while writing leaves the
    /// previous checkpoint intact, and a failed write removes its temporary file.
    pub fn write(&self, path: &Path) -> Result<(), CheckpointError> {
        let mut blocks = Vec::with_capacity(self.cells.len());
        let mut index = Vec::with_capacity(self.cells.len());
        for (c, b) in self.cells.iter().enumerate() {
            let bytes = bincode::serde::encode_to_vec(b, config()).map_err(CheckpointError::Encode)?;
            let lists = match self.lists.get(c) {
                Some(Some(l)) => bincode::serde::encode_to_vec(l, config()).map_err(CheckpointError::Encode)?,
                _ => Vec::new(),
            };
            let (mut lo, mut hi) = (
                Vector::<D>::repeat(f64::INFINITY),
                Vector::<D>::repeat(f64::NEG_INFINITY),
            );
            for x in &b.x {
                lo = lo.inf(x);
                hi = hi.sup(x);
            }
            index.push(BlockIndex {
                particles: b.len() as u64,
                bytes: bytes.len() as u64,
                lo,
                hi,
                crc: crc32fast::hash(&bytes),
                list_bytes: lists.len() as u64,
                list_crc: crc32fast::hash(&lists),
            });
            blocks.push(bytes);
            blocks.push(lists);
        }
        let meta = CheckpointMeta {
            version: self.version,
            scene: self.scene,
            driver: self.driver,
            config: self.config.clone(),
            emulation: self.state.emulation.as_ref().and_then(|r| {
                r.network.clone().map(|network| Emulation {
                    ranks: r.ranks,
                    network,
                })
            }),
            state: self.state.clone(),
            rebuilds: self.rebuilds.clone(),
            stepper: self.stepper.clone(),
            blocks: index,
        };
        let head = bincode::serde::encode_to_vec(&meta, config()).map_err(CheckpointError::Encode)?;
        let head_crc = crc32fast::hash(&head);
        write_atomic_with(path, |w| {
            w.write_all(&head)?;
            w.write_all(&head_crc.to_le_bytes())?;
            blocks.iter().try_for_each(|b| w.write_all(b))
        })
        .map_err(CheckpointError::Write)
    }

    /// Every cell's particles in one store, ordered by particle id: the same store whatever
    /// the decomposition that wrote the checkpoint (`with_gradients`: the store carries the
    /// gradient fields).
    pub fn gathered(&self, with_gradients: bool) -> Particles<D> {
        let mut all = ParticleBatch::default();
        for b in &self.cells {
            all.extend(b);
        }
        by_id(&all).to_particles(with_gradients)
    }

    /// Total particles over the cells.
    pub fn particles(&self) -> usize {
        self.cells.iter().map(|b| b.len()).sum()
    }

    /// The format version and the scene fingerprint at the start of a checkpoint file,
    /// without decoding the rest (whatever its dimension or version).
    pub fn header(path: &Path) -> Result<(u32, u64), CheckpointError> {
        let mut r = Reader::open(path)?;
        r.decode::<(u32, u64)>(false)
    }

    /// The fields that open a checkpoint file of this build's format version
    /// ([`CheckpointHeader`]); another version is an error.
    pub fn peek(path: &Path) -> Result<CheckpointHeader, CheckpointError> {
        let mut r = Reader::open(path)?;
        r.check_version()?;
        let (version, scene, driver, config, emulation) =
            r.decode::<(u32, u64, CheckpointDriver, DecompositionConfig, Option<Emulation>)>(false)?;
        Ok(CheckpointHeader {
            version,
            scene,
            driver,
            config,
            emulation,
        })
    }
}

/// A batch with its particles ordered by id.
pub fn by_id<const D: usize>(b: &ParticleBatch<D>) -> ParticleBatch<D> {
    let mut order: Vec<usize> = (0..b.len()).collect();
    order.sort_unstable_by_key(|&i| b.id[i]);
    let p = b.to_particles(false);
    let mut out = ParticleBatch::default();
    for i in order {
        out.push_from(&p, i, &Vector::zeros(), None);
    }
    out
}

/// An open checkpoint file: its head decoded, its blocks read on demand.
#[derive(Debug)]
pub struct CheckpointFile<const D: usize> {
    /// The file.
    pub path: PathBuf,
    /// Its head.
    pub meta: CheckpointMeta<D>,
    /// Where each block starts.
    offsets: Vec<u64>,
}

impl<const D: usize> CheckpointFile<D> {
    /// Opens a checkpoint file of this build's format version and reads its head; a file
    /// shorter than its index says is named truncated at once.
    pub fn open(path: &Path) -> Result<Self, CheckpointError> {
        let mut r = Reader::open(path)?;
        r.check_version()?;
        let meta: CheckpointMeta<D> = r.decode(true)?;
        let head_len = r.consumed;
        let mut stored = [0u8; 4];
        r.read_exact(&mut stored).map_err(|_| {
            r.decode_error(format!(
                "the file is truncated ({} bytes): it was cut short (a full disk or an interrupted copy?)",
                r.len
            ))
        })?;
        if r.head_crc(head_len)? != u32::from_le_bytes(stored) {
            return Err(r.decode_error(
                "the file is corrupt: its head fails its checksum (a bit changed on disk or in a copy); \
                 resume from an intact copy or run again"
                    .into(),
            ));
        }
        let mut at = r.consumed;
        let mut offsets = Vec::with_capacity(meta.blocks.len());
        for b in &meta.blocks {
            offsets.push(at);
            at = at.saturating_add(b.bytes).saturating_add(b.list_bytes);
        }
        if at != r.len {
            let why = if at > r.len {
                format!(
                    "the file is truncated ({} bytes, {at} expected): it was cut short (a full disk or an \
                     interrupted copy?)",
                    r.len
                )
            } else {
                format!("the file is corrupt ({} bytes, {at} expected)", r.len)
            };
            return Err(r.decode_error(why));
        }
        if meta.rebuilds.len() != meta.blocks.len() {
            return Err(r.decode_error("the file is corrupt (the cell counts of its head disagree)".into()));
        }
        Ok(CheckpointFile {
            path: path.to_path_buf(),
            meta,
            offsets,
        })
    }

    /// Cells in the file.
    pub fn cells(&self) -> usize {
        self.meta.blocks.len()
    }

    /// Particles of every cell.
    pub fn counts(&self) -> Vec<usize> {
        self.meta.blocks.iter().map(|b| b.particles as usize).collect()
    }

    /// The particles of cell `c` (its block alone is read).
    pub fn cell(&self, c: usize) -> Result<ParticleBatch<D>, CheckpointError> {
        let (at, index) = self.block(c)?;
        let b: ParticleBatch<D> = self.decode_at(at, index.bytes, index.crc, &format!("cell {c}"), "block")?;
        if b.len() as u64 != index.particles {
            return Err(self.corrupt(
                &format!("cell {c}"),
                format!(
                    "the file is corrupt ({} particles where its index says {})",
                    b.len(),
                    index.particles
                ),
            ));
        }
        Ok(b)
    }

    /// The lists of cell `c` (`None` when the checkpoint holds none for it), read after its
    /// particles.
    pub fn cell_lists(&self, c: usize) -> Result<Option<CellLists<D>>, CheckpointError> {
        let (at, index) = self.block(c)?;
        if index.list_bytes == 0 {
            return Ok(None);
        }
        let what = format!("cell {c}'s lists");
        let l = self.decode_at(at + index.bytes, index.list_bytes, index.list_crc, &what, "lists")?;
        Ok(Some(l))
    }

    /// Where cell `c`'s block starts, and its index entry.
    fn block(&self, c: usize) -> Result<(u64, &BlockIndex<D>), CheckpointError> {
        match (self.offsets.get(c), self.meta.blocks.get(c)) {
            (Some(&at), Some(index)) => Ok((at, index)),
            _ => Err(self.corrupt("", format!("there is no cell {c} in it"))),
        }
    }

    /// A decoding error of the part `what` (empty: the file).
    fn corrupt(&self, what: &str, why: String) -> CheckpointError {
        CheckpointError::Decode {
            path: self.path.clone(),
            dim: D,
            why: if what.is_empty() { why } else { format!("{what}: {why}") },
        }
    }

    /// Reads `len` bytes at `at`, checks them against `crc` and decodes them whole as a `T`
    /// (the part `what`, a `noun` in the checksum's error).
    fn decode_at<T: serde::de::DeserializeOwned>(
        &self,
        at: u64,
        len: u64,
        crc: u32,
        what: &str,
        noun: &str,
    ) -> Result<T, CheckpointError> {
        let read = |io| CheckpointError::Read {
            path: self.path.clone(),
            io,
        };
        let mut f = std::fs::File::open(&self.path).map_err(read)?;
        f.seek(SeekFrom::Start(at)).map_err(read)?;
        let mut bytes = vec![0u8; len as usize];
        f.read_exact(&mut bytes).map_err(read)?;
        if crc32fast::hash(&bytes) != crc {
            return Err(self.corrupt(
                what,
                format!(
                    "the file is corrupt: the {noun} fails its checksum (a bit changed on disk or in a \
                     copy); resume from an intact copy or run again"
                ),
            ));
        }
        let (v, used): (T, usize) = bincode::serde::decode_from_slice(&bytes, config())
            .map_err(|e| self.corrupt(what, decode_error_words(&e, len)))?;
        if used != bytes.len() {
            return Err(self.corrupt(
                what,
                format!("the file is corrupt (its {noun} is shorter than its index says)"),
            ));
        }
        Ok(v)
    }

    /// The whole checkpoint in memory.
    pub fn load_all(self) -> Result<Checkpoint<D>, CheckpointError> {
        let cells = (0..self.cells()).map(|c| self.cell(c)).collect::<Result<Vec<_>, _>>()?;
        let lists = (0..self.cells())
            .map(|c| self.cell_lists(c))
            .collect::<Result<Vec<_>, _>>()?;
        let m = self.meta;
        Ok(Checkpoint {
            version: m.version,
            scene: m.scene,
            driver: m.driver,
            config: m.config,
            state: m.state,
            cells,
            lists,
            rebuilds: m.rebuilds,
            stepper: m.stepper,
        })
    }
}

/// A checkpoint file read from its start, counting the bytes decoded.
struct Reader {
    path: PathBuf,
    inner: std::io::BufReader<std::fs::File>,
    consumed: u64,
    len: u64,
}

impl Read for Reader {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.consumed += n as u64;
        Ok(n)
    }
}

impl Reader {
    fn open(path: &Path) -> Result<Self, CheckpointError> {
        let read = |io| CheckpointError::Read {
            path: path.to_path_buf(),
            io,
        };
        let f = std::fs::File::open(path).map_err(read)?;
        let len = f.metadata().map_err(read)?.len();
        Ok(Reader {
            path: path.to_path_buf(),
            inner: std::io::BufReader::new(f),
            consumed: 0,
            len,
        })
    }

    /// Decodes the next value (`whole`: a whole head, whose errors are decode errors, not
    /// header errors).
    fn decode<T: serde::de::DeserializeOwned>(&mut self, whole: bool) -> Result<T, CheckpointError> {
        bincode::serde::decode_from_std_read(self, config()).map_err(|e| {
            let why = decode_error_words(&e, self.len);
            if whole {
                self.decode_error(why)
            } else {
                self.header_error(why)
            }
        })
    }

    /// Checks the format version at the start, then rewinds.
    fn check_version(&mut self) -> Result<(), CheckpointError> {
        let (version, _) = self.decode::<(u32, u64)>(false)?;
        if version != crate::PROTOCOL_VERSION {
            return Err(CheckpointError::Version {
                path: self.path.clone(),
                found: version,
            });
        }
        self.inner
            .seek(SeekFrom::Start(0))
            .map_err(|io| CheckpointError::Read {
                path: self.path.clone(),
                io,
            })?;
        self.consumed = 0;
        Ok(())
    }

    /// CRC-32 of the first `len` bytes of the file (the head).
    fn head_crc(&self, len: u64) -> Result<u32, CheckpointError> {
        let read = |io| CheckpointError::Read {
            path: self.path.clone(),
            io,
        };
        let mut f = std::fs::File::open(&self.path).map_err(read)?;
        let mut h = crc32fast::Hasher::new();
        let mut buf = vec![0u8; 1 << 16];
        let mut left = len;
        while left > 0 {
            let n = (left as usize).min(buf.len());
            f.read_exact(&mut buf[..n]).map_err(read)?;
            h.update(&buf[..n]);
            left -= n as u64;
        }
        Ok(h.finalize())
    }

    fn header_error(&self, why: String) -> CheckpointError {
        CheckpointError::Header {
            path: self.path.clone(),
            why,
        }
    }

    fn decode_error(&self, why: String) -> CheckpointError {
        CheckpointError::Decode {
            path: self.path.clone(),
            dim: 0,
            why,
        }
    }
}

/// A checkpoint decoding error in words (not the decoder's Debug form).
fn decode_error_words(e: &bincode::error::DecodeError, len: u64) -> String {
    use bincode::error::DecodeError as E;
    match e {
        E::UnexpectedEnd { additional } => format!(
            "the file is truncated ({len} bytes, at least {additional} more expected): it was cut short \
             (a full disk or an interrupted copy?)"
        ),
        E::Io { inner, .. } if inner.kind() == std::io::ErrorKind::UnexpectedEof => {
            format!("the file is truncated ({len} bytes): it was cut short (a full disk or an interrupted copy?)")
        }
        E::Utf8 { .. } | E::InvalidCharEncoding(_) => "the file is corrupt (a text field is not valid UTF-8)".into(),
        E::InvalidBooleanValue(_) | E::UnexpectedVariant { .. } | E::InvalidIntegerType { .. } => {
            "the file is corrupt (a field holds a value its type cannot have)".into()
        }
        E::LimitExceeded | E::OutsideUsizeRange(_) => {
            "the file is corrupt (a length field is larger than the file could hold)".into()
        }
        _ => format!("the file is corrupt ({e})"),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("csph-ck-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).expect("scratch");
        d
    }

    fn batch(ids: std::ops::Range<u64>) -> ParticleBatch<2> {
        let mut p = Particles::<2>::new(false);
        for i in ids {
            p.push(
                i,
                0,
                Vector::<2>::new(i as f64, -(i as f64)),
                Vector::<2>::zeros(),
                1.0,
                1.0,
                1.0,
            );
        }
        ParticleBatch::of(&p)
    }

    fn checkpoint(scene: u64) -> Checkpoint<2> {
        Checkpoint {
            version: crate::PROTOCOL_VERSION,
            scene,
            driver: CheckpointDriver::Runtime,
            config: DecompositionConfig::default(),
            state: CoordinatorState::new(vec![Vector::<2>::zeros(); 3]),
            cells: vec![batch(0..5), batch(5..5), batch(5..12)],
            lists: vec![None; 3],
            rebuilds: vec![1, 2, 3],
            stepper: None,
        }
    }

    #[test]
    fn a_checkpoint_reads_back_whole_and_cell_by_cell() {
        let path = scratch("blocks").join("checkpoint.bin");
        let ck = checkpoint(0x1234_5678_9abc_def0);
        ck.write(&path).expect("write");
        assert_eq!(
            Checkpoint::<2>::header(&path).expect("header"),
            (crate::PROTOCOL_VERSION, 0x1234_5678_9abc_def0)
        );
        let f = CheckpointFile::<2>::open(&path).expect("open");
        assert_eq!(f.counts(), vec![5, 0, 7]);
        assert_eq!(f.meta.blocks[2].lo, Vector::<2>::new(5.0, -11.0));
        assert_eq!(f.meta.blocks[2].hi, Vector::<2>::new(11.0, -5.0));
        assert_eq!(f.cell(2).expect("cell 2"), ck.cells[2]);
        assert_eq!(f.cell(1).expect("cell 1"), ck.cells[1]);
        let back = f.load_all().expect("all");
        assert_eq!(back.cells, ck.cells);
        assert_eq!(back.rebuilds, ck.rebuilds);
        let all = back.gathered(false);
        assert_eq!(all.id, (0..12).collect::<Vec<u64>>());
    }

    #[test]
    fn a_truncated_or_empty_checkpoint_is_named_so() {
        let path = scratch("truncated").join("checkpoint.bin");
        checkpoint(7).write(&path).expect("write");
        let bytes = std::fs::read(&path).expect("read");
        std::fs::write(&path, &bytes[..bytes.len() - 3]).expect("truncate");
        let e = Checkpoint::<2>::read(&path)
            .expect_err("a truncated checkpoint")
            .to_string();
        assert!(e.contains("truncated") && e.contains("checkpoint.bin"), "{e}");
        assert!(!e.contains("UnexpectedEnd"), "the decoder's Debug form: {e}");
        std::fs::write(&path, &bytes[..bytes.len() / 8]).expect("truncate more");
        let e = Checkpoint::<2>::read(&path).expect_err("a truncated head").to_string();
        assert!(e.contains("truncated"), "{e}");
        std::fs::write(&path, b"").expect("empty");
        let e = Checkpoint::<2>::read(&path).expect_err("an empty file").to_string();
        assert!(e.contains("truncated") && e.contains("checkpoint.bin"), "{e}");
    }

    #[test]
    fn a_flipped_bit_is_refused_in_the_head_and_in_a_block() {
        let path = scratch("flipped").join("checkpoint.bin");
        let ck = checkpoint(7);
        ck.write(&path).expect("write");
        let bytes = std::fs::read(&path).expect("read");
        let index = CheckpointFile::<2>::open(&path).expect("intact").meta.blocks;
        let blocks: u64 = index.iter().map(|b| b.bytes).sum();
        let head_end = bytes.len() - blocks as usize;
        // every fifth bit of the last block (cell 2), then bits spread over the head and its
        // checksum
        let block2 = head_end + (index[0].bytes + index[1].bytes) as usize;
        for bit in (block2 * 8..bytes.len() * 8).step_by(5) {
            let mut b = bytes.clone();
            b[bit / 8] ^= 1 << (bit % 8);
            std::fs::write(&path, &b).expect("flip");
            let f = CheckpointFile::<2>::open(&path).expect("the head is intact");
            let e = f.cell(2).expect_err("a flipped bit in cell 2's block").to_string();
            assert!(e.contains("checksum") && e.contains("cell 2"), "bit {bit}: {e}");
            assert_eq!(f.cell(0).expect("cell 0 is intact"), ck.cells[0]);
        }
        for bit in (0..head_end * 8).step_by(7) {
            let mut b = bytes.clone();
            b[bit / 8] ^= 1 << (bit % 8);
            std::fs::write(&path, &b).expect("flip");
            // the version or the lengths may break first; never a silent success
            let e = Checkpoint::<2>::read(&path).expect_err("a flipped bit in the head");
            assert!(e.to_string().contains("checkpoint.bin"), "bit {bit}: {e}");
        }
    }

    #[test]
    fn a_failed_checkpoint_write_removes_its_temporary() {
        let dir = scratch("failed");
        // the rename fails (as for root too): checkpoint.bin is a non-empty folder
        let path = dir.join("checkpoint.bin");
        std::fs::create_dir_all(path.join("x")).expect("blocking folder");
        let e = checkpoint(1)
            .write(&path)
            .expect_err("the rename must fail")
            .to_string();
        assert!(e.contains("checkpoint.bin"), "{e}");
        assert!(
            !dir.join("checkpoint.bin.tmp").exists(),
            "the temporary file was left behind"
        );
    }
}
