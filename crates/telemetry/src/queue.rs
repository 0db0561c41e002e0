//! The bounded on-disk queue of messages waiting for the broker's acknowledgement.
//!
//! One `queue-file` FIFO per kind (`status.queue`, `estimate.queue`, ...), each element the
//! message's `seq` (8 bytes, little endian) then its JSON. `queue-file` commits every change
//! by rewriting a CRC-checked header last, so a crash mid-write leaves the previous state; a
//! separate file per kind lets the bound drop the oldest displacement (then estimate) without
//! touching the rest, and delivery merges the four by `seq`, so the order is the publishing
//! order. `last_seq` keeps the device's last `seq` once the queue has emptied.

use crate::{Dropped, Kind, TelemetryError};
use queue_file::QueueFile;
use std::collections::{BTreeSet, VecDeque};
use std::path::{Path, PathBuf};

/// Bytes each element carries besides the JSON (its `seq`), and what `queue-file` adds.
const ELEMENT_OVERHEAD: u64 = 8 + 16;

/// What [`DiskQueue::push`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Pushed {
    /// Queued.
    Queued,
    /// Not queued: the bound is reached and this kind is the first to go.
    Dropped,
}

/// One message of the queue, as read back for delivery.
#[derive(Debug, Clone)]
pub(crate) struct Queued {
    pub kind: Kind,
    pub seq: u64,
    pub json: Vec<u8>,
}

/// The queue (see the module doc).
pub(crate) struct DiskQueue {
    dir: PathBuf,
    /// Held while the queue is open: a second gallop on the same directory would interleave
    /// its writes with ours.
    _lock: std::fs::File,
    files: Vec<QueueFile>,
    /// Per kind, `(seq, bytes)` of every element, oldest first (the files' order).
    meta: [VecDeque<(u64, u64)>; 4],
    /// Per kind, how many of the oldest elements are with the MQTT client, not yet acked.
    handed: [usize; 4],
    /// Per kind, seqs acknowledged out of order, waiting for the older ones.
    acked: [BTreeSet<u64>; 4],
    bytes: u64,
    bound_bytes: u64,
    /// Dropped since this process opened the queue.
    pub dropped: Dropped,
    /// The device's last seq (queued or delivered).
    last_seq: u64,
    /// Problems met reading the queue back (a damaged file), for the health.
    pub notes: Vec<String>,
}

fn io_err(path: &Path, source: std::io::Error) -> TelemetryError {
    TelemetryError::File {
        path: path.display().to_string(),
        source,
    }
}

fn qf_err(path: &Path, e: queue_file::Error) -> TelemetryError {
    io_err(path, std::io::Error::other(e.to_string()))
}

impl DiskQueue {
    /// Opens (or creates) the queue in `dir`, holding at most `bound_bytes` of droppable
    /// messages.
    pub fn open(dir: &Path, bound_bytes: u64) -> Result<Self, TelemetryError> {
        std::fs::create_dir_all(dir).map_err(|e| io_err(dir, e))?;
        let lock_path = dir.join("lock");
        let lock = std::fs::OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&lock_path)
            .map_err(|e| io_err(&lock_path, e))?;
        // Fully qualified: std's own `File::try_lock` (newer than this workspace's MSRV)
        // would otherwise be picked.
        if fs4::FileExt::try_lock(&lock).is_err() {
            return Err(TelemetryError::Config(format!(
                "--queue-dir {}: another gallop is using this queue (two monitors need their own --device or --queue-dir)",
                dir.display()
            )));
        }
        let mut q = DiskQueue {
            dir: dir.to_path_buf(),
            _lock: lock,
            files: Vec::new(),
            meta: Default::default(),
            handed: [0; 4],
            acked: Default::default(),
            bytes: 0,
            bound_bytes,
            dropped: Dropped::default(),
            last_seq: 0,
            notes: Vec::new(),
        };
        let seq_path = q.seq_path();
        if let Ok(text) = std::fs::read_to_string(&seq_path) {
            match text.trim().parse::<u64>() {
                Ok(s) => q.last_seq = s,
                Err(_) => q.notes.push(format!(
                    "{}: `{}` is not a sequence number; seq continues from the queue",
                    seq_path.display(),
                    text.trim()
                )),
            }
        }
        for kind in Kind::ALL {
            let file = q.open_kind(kind)?;
            q.files.push(file);
        }
        Ok(q)
    }

    fn seq_path(&self) -> PathBuf {
        self.dir.join("last_seq")
    }

    fn kind_path(&self, kind: Kind) -> PathBuf {
        self.dir.join(format!("{}.queue", kind.name()))
    }

    /// Opens one kind's file and reads its elements' seqs; a damaged file is set aside (and
    /// said so in `notes`) rather than blocking the monitor.
    fn open_kind(&mut self, kind: Kind) -> Result<QueueFile, TelemetryError> {
        let path = self.kind_path(kind);
        let mut file = match QueueFile::open(&path) {
            Ok(f) => f,
            Err(e) => {
                let aside = path.with_extension("queue.damaged");
                std::fs::rename(&path, &aside).map_err(|e| io_err(&path, e))?;
                self.notes.push(format!(
                    "{}: unreadable ({e}); moved to {} and started empty",
                    path.display(),
                    aside.display()
                ));
                QueueFile::open(&path).map_err(|e| qf_err(&path, e))?
            }
        };
        // The OS has every write when the process dies; fsync per message would cost more
        // than a monitor's message rate allows on an SD card, and power loss is what the
        // CRCs catch.
        file.set_sync_writes(false);
        let mut good: Vec<Vec<u8>> = Vec::new();
        for e in file.iter() {
            if e.len() < 8 {
                break;
            }
            good.push(e);
        }
        let size = file.size();
        if good.len() < size {
            // A damaged element: keep the ones before it, count the rest as dropped.
            self.notes.push(format!(
                "{}: element {} of {size} is damaged; {} {kind} message(s) after it are lost",
                path.display(),
                good.len() + 1,
                size - good.len()
            ));
            for _ in good.len()..size {
                self.dropped.count(kind);
            }
            drop(file);
            std::fs::remove_file(&path).map_err(|e| io_err(&path, e))?;
            file = QueueFile::open(&path).map_err(|e| qf_err(&path, e))?;
            file.set_sync_writes(false);
            file.add_n(&good).map_err(|e| qf_err(&path, e))?;
        }
        for e in &good {
            let seq = u64::from_le_bytes(e[..8].try_into().unwrap_or_default());
            self.last_seq = self.last_seq.max(seq);
            let n = e.len() as u64 + 16;
            self.meta[kind.index()].push_back((seq, n));
            self.bytes += n;
        }
        Ok(file)
    }

    /// The device's last seq (0 for a new queue).
    pub fn last_seq(&self) -> u64 {
        self.last_seq
    }

    /// Messages queued.
    pub fn messages(&self) -> u64 {
        self.meta.iter().map(|m| m.len() as u64).sum()
    }

    /// Their bytes on disk (about).
    pub fn bytes(&self) -> u64 {
        self.bytes
    }

    /// Whether alarms and status alone exceed the bound.
    pub fn over_bound(&self) -> bool {
        self.bytes > self.bound_bytes
    }

    /// Queues one message, first dropping the oldest displacement, then estimate messages
    /// while the bound would be exceeded (this one included, when it is the oldest of the
    /// kind to go). Alarms and status are always queued.
    pub fn push(&mut self, kind: Kind, seq: u64, json: &[u8]) -> Result<Pushed, TelemetryError> {
        let n = json.len() as u64 + ELEMENT_OVERHEAD;
        while self.bytes + n > self.bound_bytes {
            let victim = [Kind::Displacement, Kind::Estimate]
                .into_iter()
                .find(|&k| !self.meta[k.index()].is_empty() || k == kind);
            match victim {
                Some(k) if self.meta[k.index()].is_empty() => {
                    self.dropped.count(kind);
                    self.last_seq = self.last_seq.max(seq);
                    return Ok(Pushed::Dropped);
                }
                Some(k) => self.drop_oldest(k)?,
                None => break,
            }
        }
        let mut element = Vec::with_capacity(json.len() + 8);
        element.extend_from_slice(&seq.to_le_bytes());
        element.extend_from_slice(json);
        let path = self.kind_path(kind);
        self.files[kind.index()]
            .add(&element)
            .map_err(|e| qf_err(&path, e))?;
        self.meta[kind.index()].push_back((seq, n));
        self.bytes += n;
        self.last_seq = self.last_seq.max(seq);
        Ok(Pushed::Queued)
    }

    fn drop_oldest(&mut self, kind: Kind) -> Result<(), TelemetryError> {
        self.remove_front(kind)?;
        self.dropped.count(kind);
        Ok(())
    }

    /// Removes the oldest element of `kind` (it was acknowledged or dropped).
    fn remove_front(&mut self, kind: Kind) -> Result<(), TelemetryError> {
        let k = kind.index();
        let Some((seq, n)) = self.meta[k].front().copied() else {
            return Ok(());
        };
        if self.messages() == 1 {
            // Before the last element goes, so that seq survives a crash right after.
            self.write_last_seq()?;
        }
        let path = self.kind_path(kind);
        self.files[k].remove().map_err(|e| qf_err(&path, e))?;
        self.meta[k].pop_front();
        self.acked[k].remove(&seq);
        self.bytes = self.bytes.saturating_sub(n);
        self.handed[k] = self.handed[k].saturating_sub(1);
        Ok(())
    }

    /// Writes `last_seq` (a temporary file renamed over the old: never half written).
    pub fn write_last_seq(&self) -> Result<(), TelemetryError> {
        let path = self.seq_path();
        let tmp = self.dir.join("last_seq.tmp");
        std::fs::write(&tmp, format!("{}\n", self.last_seq)).map_err(|e| io_err(&tmp, e))?;
        std::fs::rename(&tmp, &path).map_err(|e| io_err(&path, e))
    }

    /// The oldest message not yet with the client (lowest seq over the kinds), marked as
    /// handed.
    pub fn next_unsent(&mut self) -> Result<Option<Queued>, TelemetryError> {
        let next = Kind::ALL
            .into_iter()
            .filter_map(|k| {
                let i = k.index();
                self.meta[i].get(self.handed[i]).map(|&(seq, _)| (seq, k))
            })
            .min();
        let Some((seq, kind)) = next else {
            return Ok(None);
        };
        let i = kind.index();
        let element = self.files[i].iter().nth(self.handed[i]);
        let path = self.kind_path(kind);
        let element = element.ok_or_else(|| {
            io_err(
                &path,
                std::io::Error::other(format!("message {seq} could not be read back")),
            )
        })?;
        self.handed[i] += 1;
        Ok(Some(Queued {
            kind,
            seq,
            json: element[8..].to_vec(),
        }))
    }

    /// The broker acknowledged `seq` of `kind`: it leaves the queue with every older
    /// acknowledged one. An ack for a message the bound dropped meanwhile is ignored.
    pub fn ack(&mut self, kind: Kind, seq: u64) -> Result<(), TelemetryError> {
        let k = kind.index();
        if !self.meta[k]
            .iter()
            .take(self.handed[k])
            .any(|&(s, _)| s == seq)
        {
            return Ok(());
        }
        self.acked[k].insert(seq);
        while let Some(&(front, _)) = self.meta[k].front() {
            if !self.acked[k].contains(&front) {
                break;
            }
            self.remove_front(kind)?;
        }
        Ok(())
    }

    /// The link dropped: everything with the client is sent again after the reconnect.
    pub fn unhand_all(&mut self) {
        self.handed = [0; 4];
        for a in &mut self.acked {
            a.clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fill(dir: &Path, n: u64) {
        let mut q = DiskQueue::open(dir, 1 << 20).unwrap();
        for seq in 1..=n {
            let json = format!("{{\"marker\":\"message-{seq:03}\"}}");
            q.push(Kind::Estimate, seq, json.as_bytes()).unwrap();
        }
    }

    fn seqs(q: &mut DiskQueue) -> Vec<u64> {
        std::iter::from_fn(|| q.next_unsent().unwrap().map(|m| m.seq)).collect()
    }

    #[test]
    fn a_torn_append_after_the_last_commit_is_ignored() {
        let dir = tempfile::tempdir().unwrap();
        fill(dir.path(), 5);
        // What a crash in the middle of writing a sixth element leaves: bytes past the
        // committed header's end.
        let path = dir.path().join("estimate.queue");
        let mut bytes = std::fs::read(&path).unwrap();
        bytes.extend_from_slice(&[0xAB; 300]);
        std::fs::write(&path, bytes).unwrap();
        let mut q = DiskQueue::open(dir.path(), 1 << 20).unwrap();
        assert_eq!(seqs(&mut q), [1, 2, 3, 4, 5]);
        assert_eq!(q.last_seq(), 5);
    }

    #[test]
    fn a_damaged_element_keeps_the_ones_before_and_counts_the_rest() {
        let dir = tempfile::tempdir().unwrap();
        fill(dir.path(), 5);
        let path = dir.path().join("estimate.queue");
        let mut bytes = std::fs::read(&path).unwrap();
        let at = bytes.windows(11).position(|w| w == b"message-004").unwrap();
        bytes[at] ^= 0xFF;
        std::fs::write(&path, bytes).unwrap();
        let mut q = DiskQueue::open(dir.path(), 1 << 20).unwrap();
        assert_eq!(seqs(&mut q), [1, 2, 3]);
        assert_eq!(q.dropped.estimate, 2);
        assert!(q.notes[0].contains("damaged"), "{:?}", q.notes);
    }

    #[test]
    fn one_queue_one_user() {
        let dir = tempfile::tempdir().unwrap();
        let q = DiskQueue::open(dir.path(), 1 << 20).unwrap();
        let e = DiskQueue::open(dir.path(), 1 << 20)
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("another gallop"), "{e}");
        drop(q);
        assert!(DiskQueue::open(dir.path(), 1 << 20).is_ok());
    }

    #[test]
    fn acks_out_of_order_leave_in_order() {
        let dir = tempfile::tempdir().unwrap();
        fill(dir.path(), 3);
        let mut q = DiskQueue::open(dir.path(), 1 << 20).unwrap();
        assert_eq!(seqs(&mut q), [1, 2, 3]);
        q.ack(Kind::Estimate, 2).unwrap();
        assert_eq!(q.messages(), 3, "2 waits for 1");
        q.ack(Kind::Estimate, 1).unwrap();
        assert_eq!(q.messages(), 1);
        q.ack(Kind::Estimate, 3).unwrap();
        assert_eq!(q.messages(), 0);
        drop(q);
        assert_eq!(DiskQueue::open(dir.path(), 1 << 20).unwrap().last_seq(), 3);
    }
}
