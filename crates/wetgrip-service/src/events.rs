//! How a job's changes reach the streams that follow it: the one seam
//! between writers (workers, dismissals) and readers (SSE, synchronous
//! execution). In-process broadcast today; when API and workers run on
//! different machines this is what becomes store-backed. The database stays
//! the record: an event only says "read job X again".

use std::sync::Arc;
use std::time::Duration;
use tokio::sync::broadcast;

/// Room for bursts of changes before a slow reader lags (a lagging reader
/// just reads its job again).
const CAPACITY: usize = 256;

/// The publisher side, one per process.
#[derive(Debug, Clone)]
pub struct JobEvents {
    tx: broadcast::Sender<Arc<str>>,
}

impl Default for JobEvents {
    fn default() -> Self {
        JobEvents {
            tx: broadcast::channel(CAPACITY).0,
        }
    }
}

impl JobEvents {
    /// Tells every follower that job `id` changed in the store.
    pub fn changed(&self, id: &str) {
        // No follower is no error.
        let _ = self.tx.send(Arc::from(id));
    }

    /// A follower; subscribe before reading the job, so no change between
    /// the read and the wait is missed.
    pub fn subscribe(&self) -> JobWatch {
        JobWatch {
            rx: self.tx.subscribe(),
        }
    }
}

/// The follower side.
#[derive(Debug)]
pub struct JobWatch {
    rx: broadcast::Receiver<Arc<str>>,
}

impl JobWatch {
    /// Waits until job `id` may have changed, or `at_most` has passed (for
    /// changes written by another process).
    pub async fn changed(&mut self, id: &str, at_most: Duration) {
        let wait = async {
            loop {
                match self.rx.recv().await {
                    Ok(job) if &*job == id => return,
                    Ok(_) => continue,
                    // Missed events may have been ours; the channel never closes
                    // while the state lives, but a closed one must not spin.
                    Err(broadcast::error::RecvError::Lagged(_)) => return,
                    Err(broadcast::error::RecvError::Closed) => std::future::pending::<()>().await,
                }
            }
        };
        let _ = tokio::time::timeout(at_most, wait).await;
    }
}

#[cfg(test)]
mod tests;
