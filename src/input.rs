//! Files named from outside (a service request, a topic, an action goal, the command line):
//! read only when they are regular files, and only up to a size cap.
//!
//! A path can name anything: `/dev/zero` reads forever, a FIFO blocks the reader until a
//! writer comes, a folder is no file, and a huge file takes the machine's memory. Every file
//! that arrives from outside is read here, so none of them can make a node read without bound
//! or stall it: the path is checked before it is opened, opened without blocking, checked
//! again on the open descriptor (the path may have been swapped), and read at most up to its
//! cap.

use std::fs::{File, Metadata, OpenOptions};
use std::io::{self, Read};
use std::os::unix::fs::{FileTypeExt, OpenOptionsExt};
use std::path::Path;

/// What a file is, and the most of it that is read.
#[derive(Clone, Copy, Debug)]
pub struct Cap {
    pub what: &'static str,
    pub bytes: u64,
}

/// A model file or a checkpoint: trained models are tens to hundreds of kilobytes; 64 MiB
/// leaves room for far larger profiles and bounds a node's memory to a few hundred MB.
pub const MODEL: Cap = Cap {
    what: "a model file",
    bytes: 64 << 20,
};

/// A YAML configuration or ROS params file: the shipped ones are a few kilobytes.
pub const CONFIG: Cap = Cap {
    what: "a configuration file",
    bytes: 1 << 20,
};

/// An evaluation's JSON (`reskill evaluate --json`): a few kilobytes.
pub const EVALUATION: Cap = Cap {
    what: "an evaluation file",
    bytes: 16 << 20,
};

/// A bag, which play and replay read whole: 1 GiB is about four and a half hours of the node
/// set's topics (3.7 MB a minute).
pub const BAG: Cap = Cap {
    what: "a bag",
    bytes: 1 << 30,
};

/// Reads `file` whole if it is a regular file of at most `cap.bytes`; otherwise an error that
/// says why it was refused.
pub fn read(file: &Path, cap: Cap) -> io::Result<Vec<u8>> {
    // stat() first, so that a device or a FIFO is never even opened.
    regular(&std::fs::metadata(file)?, cap)?;
    // O_NONBLOCK: were the path swapped for a FIFO since, opening it returns at once instead of
    // waiting for a writer (regular files ignore the flag).
    let f: File = OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK | libc::O_NOCTTY)
        .open(file)?;
    let size = regular(&f.metadata()?, cap)?;
    let mut bytes = Vec::with_capacity(size as usize);
    f.take(cap.bytes + 1).read_to_end(&mut bytes)?;
    if bytes.len() as u64 > cap.bytes {
        return Err(too_large(
            bytes.len() as u64,
            cap,
            " (it grew while it was read)",
        ));
    }
    Ok(bytes)
}

/// `read`, as UTF-8 text.
pub fn read_text(file: &Path, cap: Cap) -> io::Result<String> {
    String::from_utf8(read(file, cap)?)
        .map_err(|e| io::Error::new(io::ErrorKind::InvalidData, format!("not UTF-8 text: {e}")))
}

/// Checks that `file` may be written (replaced by a new file): it is absent or a regular file.
/// Writing "into" a device, a FIFO or a folder would block, fill the disk or replace the node.
pub fn writable(file: &Path) -> io::Result<()> {
    match std::fs::symlink_metadata(file) {
        Err(e) if e.kind() == io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e),
        Ok(m) if m.file_type().is_file() => Ok(()),
        Ok(m) => Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!(
                "is {}, not a regular file; only regular files are written",
                kind(&m)
            ),
        )),
    }
}

/// The size of a regular file within its cap, or why it is refused.
fn regular(m: &Metadata, cap: Cap) -> io::Result<u64> {
    if !m.file_type().is_file() {
        return Err(io::Error::new(
            io::ErrorKind::InvalidInput,
            format!(
                "is {}, not a regular file; only regular files are read",
                kind(m)
            ),
        ));
    }
    if m.len() > cap.bytes {
        return Err(too_large(m.len(), cap, ""));
    }
    Ok(m.len())
}

fn too_large(size: u64, cap: Cap, note: &str) -> io::Error {
    io::Error::new(
        io::ErrorKind::InvalidInput,
        format!(
            "{size} bytes{note}, over the {} limit for {}",
            mib(cap.bytes),
            cap.what
        ),
    )
}

fn mib(bytes: u64) -> String {
    format!("{} MiB", bytes >> 20)
}

fn kind(m: &Metadata) -> &'static str {
    let t = m.file_type();
    if t.is_dir() {
        "a folder"
    } else if t.is_fifo() {
        "a FIFO"
    } else if t.is_char_device() {
        "a character device"
    } else if t.is_block_device() {
        "a block device"
    } else if t.is_socket() {
        "a socket"
    } else if t.is_symlink() {
        "a symbolic link"
    } else {
        "not a file"
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::{Duration, Instant};

    fn dir(name: &str) -> std::path::PathBuf {
        let d = std::env::temp_dir().join(format!("reskill-input-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn refused(file: &Path, cap: Cap) -> String {
        let t0 = Instant::now();
        let e = read(file, cap).expect_err("refused");
        // Refused without reading: well within a second even on a loaded machine.
        assert!(t0.elapsed() < Duration::from_secs(1), "{:?}", t0.elapsed());
        e.to_string()
    }

    #[test]
    fn devices_fifos_and_folders_are_refused_without_blocking() {
        assert!(refused(Path::new("/dev/zero"), MODEL).contains("a character device"));
        let d = dir("kinds");
        assert!(refused(&d, MODEL).contains("a folder"));
        let fifo = d.join("fifo");
        let _ = std::fs::remove_file(&fifo);
        let c = std::ffi::CString::new(fifo.to_str().unwrap()).unwrap();
        assert_eq!(unsafe { libc::mkfifo(c.as_ptr(), 0o600) }, 0);
        // No writer ever opens it: a blocking open would wait forever.
        assert!(refused(&fifo, MODEL).contains("a FIFO"));
        for p in [&fifo, &d] {
            let e = writable(p).expect_err("not writable").to_string();
            assert!(e.contains("not a regular file"), "{e}");
        }
        assert!(writable(Path::new("/dev/zero")).is_err());
    }

    #[test]
    fn a_file_over_its_cap_is_refused_and_one_within_is_read() {
        let d = dir("cap");
        let small = Cap {
            what: "a test file",
            bytes: 1 << 20,
        };
        let big = d.join("big");
        // Sparse: the size is there without writing it.
        File::create(&big)
            .unwrap()
            .set_len(small.bytes + 1)
            .unwrap();
        let e = refused(&big, small);
        assert!(
            e.contains("1048577 bytes") && e.contains("1 MiB limit for a test file"),
            "{e}"
        );
        let ok = d.join("ok");
        std::fs::write(&ok, b"hello").unwrap();
        assert_eq!(read(&ok, small).unwrap(), b"hello");
        assert_eq!(read_text(&ok, small).unwrap(), "hello");
        assert!(writable(&ok).is_ok() && writable(&d.join("absent")).is_ok());
        std::fs::write(&ok, [0xff, 0xfe]).unwrap();
        assert!(
            read_text(&ok, small)
                .unwrap_err()
                .to_string()
                .contains("UTF-8")
        );
    }
}
