//! `.npy` writers and readers (npyz), written atomically.
//!
//! Arrays are flat slices in C order (last index fastest) plus a shape, which is what
//! `np.load` returns and what numpy code indexes without a transpose. An `.npz` is a zip archive
//! of `.npy` members stored uncompressed, exactly like `np.savez`; it is assembled with the
//! `zip` crate directly (no compression codecs compiled) rather than npyz's `npz` feature,
//! which would pull in zip's full default feature set (bzip2, zstd, AES).

use crate::error::{Result, SpindleError};
use crate::export::atomic::write_with;
use npyz::{AutoSerialize, Deserialize, NpyFile, Order, Serialize, WriterBuilder};
use std::collections::HashSet;
use std::fs::File;
use std::io::{self, BufReader, BufWriter, Write};
use std::path::Path;

/// Number of elements a shape describes, or an error naming `path` if it overflows or
/// disagrees with `len`.
fn check_shape(path: &Path, what: &str, shape: &[u64], len: usize) -> Result<()> {
    let count = shape.iter().try_fold(1u64, |acc, &d| acc.checked_mul(d));
    if count != Some(len as u64) {
        return Err(SpindleError::invalid(
            format!("shape of {what} in {}", path.display()),
            format!("{shape:?}"),
            format!(
                "describes {} elements but the data has {len}",
                count.map_or("too many".to_string(), |c| c.to_string())
            ),
        ));
    }
    Ok(())
}

/// Streams one array (header + data) into `w`.
fn write_array<T: AutoSerialize, W: Write>(w: W, shape: &[u64], data: &[T]) -> io::Result<()> {
    let mut writer = npyz::WriteOptions::new()
        .default_dtype()
        .shape(shape)
        .writer(w)
        .begin_nd()?;
    for v in data {
        writer.push(v)?;
    }
    writer.finish()
}

/// Characters of the longest string (numpy's `<U` width; at least 1, as numpy writes `<U1`
/// for empty strings).
fn str_width(data: &[&str]) -> usize {
    data.iter()
        .map(|s| s.chars().count())
        .max()
        .unwrap_or(0)
        .max(1)
}

/// Streams a string array as `<U{width}` (UTF-32, what `np.array(["a", "bc"])` holds).
fn write_str_array<W: Write>(w: W, shape: &[u64], data: &[&str]) -> io::Result<()> {
    let dtype: npyz::TypeStr = format!("<U{}", str_width(data))
        .parse()
        .map_err(|e| io::Error::new(io::ErrorKind::InvalidInput, format!("{e}")))?;
    let mut writer = npyz::WriteOptions::<str>::new()
        .dtype(npyz::DType::Plain(dtype))
        .shape(shape)
        .writer(w)
        .begin_nd()?;
    for s in data {
        writer.push(s)?;
    }
    writer.finish()
}

/// Writes `data` (C order) with `shape` to `path` as a `.npy` file, atomically.
///
/// The dtype follows `T` (`f64` → `<f8`, `u32` → `<u4`, `u8` → `|u1`, …).
pub fn write_npy<T: AutoSerialize + Serialize>(
    path: &Path,
    shape: &[u64],
    data: &[T],
) -> Result<()> {
    check_shape(path, "array", shape, data.len())?;
    write_with(path, |f| {
        let mut w = BufWriter::new(f);
        write_array(&mut w, shape, data)?;
        w.flush()
    })
}

/// Reads a C-order `.npy` file as `(shape, data)`. Fails if the file's dtype is not `T`'s
/// (npyz does not convert between dtypes) or if it is stored in Fortran order.
pub fn read_npy<T: Deserialize>(path: &Path) -> Result<(Vec<u64>, Vec<T>)> {
    let file = File::open(path).map_err(|e| SpindleError::io(path, e))?;
    read_array(BufReader::new(file)).map_err(|e| SpindleError::io(path, e))
}

fn read_array<T: Deserialize, R: io::Read>(r: R) -> io::Result<(Vec<u64>, Vec<T>)> {
    let npy = NpyFile::new(r)?;
    if npy.order() == Order::Fortran {
        return Err(io::Error::new(
            io::ErrorKind::InvalidData,
            "array is in Fortran order; spindle reads C order only",
        ));
    }
    let shape = npy.shape().to_vec();
    let data = npy.into_vec::<T>()?;
    Ok((shape, data))
}

/// [`read_npy`] for `<f8` arrays.
pub fn read_npy_f64(path: &Path) -> Result<(Vec<u64>, Vec<f64>)> {
    read_npy(path)
}

/// [`read_npy`] for `<u4` arrays.
pub fn read_npy_u32(path: &Path) -> Result<(Vec<u64>, Vec<u32>)> {
    read_npy(path)
}

/// [`read_npy`] for `|u1` arrays.
pub fn read_npy_u8(path: &Path) -> Result<(Vec<u64>, Vec<u8>)> {
    read_npy(path)
}

/// Data of one `.npz` member, borrowed so that large recordings are not copied.
#[derive(Debug, Clone, Copy)]
pub enum NpzData<'a> {
    F64(&'a [f64]),
    U32(&'a [u32]),
    U8(&'a [u8]),
    /// Text, stored as numpy's fixed-width unicode (`<U{longest}`), e.g. layer names.
    Str(&'a [&'a str]),
}

impl NpzData<'_> {
    fn len(&self) -> usize {
        match self {
            NpzData::F64(d) => d.len(),
            NpzData::U32(d) => d.len(),
            NpzData::U8(d) => d.len(),
            NpzData::Str(d) => d.len(),
        }
    }

    fn size_bytes(&self) -> u64 {
        match self {
            NpzData::F64(d) => 8 * d.len() as u64,
            NpzData::U32(d) => 4 * d.len() as u64,
            NpzData::U8(d) => d.len() as u64,
            NpzData::Str(d) => 4 * (d.len() * str_width(d)) as u64,
        }
    }
}

/// One named array of an `.npz` archive: `np.load(path)[name]` has this shape and data.
#[derive(Debug, Clone, Copy)]
pub struct NpzEntry<'a> {
    pub name: &'a str,
    pub shape: &'a [u64],
    pub data: NpzData<'a>,
}

/// Writes `arrays` to `path` as an uncompressed `.npz` archive (as `np.savez` does), atomically.
///
/// Every entry is checked before anything is written: names must be non-empty and distinct,
/// and each shape must match its data length.
pub fn write_npz(path: &Path, arrays: &[NpzEntry]) -> Result<()> {
    let mut seen = HashSet::new();
    for entry in arrays {
        if entry.name.is_empty() || !seen.insert(entry.name) {
            return Err(SpindleError::invalid(
                format!("array name in {}", path.display()),
                format!("{:?}", entry.name),
                "names must be non-empty and distinct",
            ));
        }
        check_shape(
            path,
            &format!("array `{}`", entry.name),
            entry.shape,
            entry.data.len(),
        )?;
    }
    write_with(path, |f| {
        let mut zip = zip::ZipWriter::new(BufWriter::new(f));
        for entry in arrays {
            // Zip64 only where needed; the header adds at most a few kB to the data.
            let large = entry.data.size_bytes() > u64::from(u32::MAX) - (1 << 20);
            let options = zip::write::FileOptions::default()
                .compression_method(zip::CompressionMethod::Stored)
                .large_file(large);
            zip.start_file(npyz::npz::file_name_from_array_name(entry.name), options)
                .map_err(io::Error::from)?;
            match entry.data {
                NpzData::F64(d) => write_array(&mut zip, entry.shape, d)?,
                NpzData::U32(d) => write_array(&mut zip, entry.shape, d)?,
                NpzData::U8(d) => write_array(&mut zip, entry.shape, d)?,
                NpzData::Str(d) => write_str_array(&mut zip, entry.shape, d)?,
            }
        }
        let mut w = zip.finish().map_err(io::Error::from)?;
        w.flush()
    })
}

/// Reads the array `name` of an `.npz` archive as `(shape, data)`; `T` must match its dtype.
pub fn read_npz<T: Deserialize>(path: &Path, name: &str) -> Result<(Vec<u64>, Vec<T>)> {
    let io_err = |e| SpindleError::io(path, e);
    let file = File::open(path).map_err(io_err)?;
    let mut zip = zip::ZipArchive::new(BufReader::new(file)).map_err(|e| io_err(e.into()))?;
    let member = zip
        .by_name(&npyz::npz::file_name_from_array_name(name))
        .map_err(|e| match e {
            zip::result::ZipError::FileNotFound => io_err(io::Error::new(
                io::ErrorKind::NotFound,
                format!("no array named `{name}`"),
            )),
            other => io_err(other.into()),
        })?;
    read_array(member).map_err(io_err)
}
