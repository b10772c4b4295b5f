//! Bounded input queues with the two overflow policies a graph can ask for.
//!
//! Each input of a node has one queue; every upstream edge feeding it holds a [`QueueSender`].
//! The input has ended when every sender has been dropped (the channel disconnects), which is
//! also how the instances of a work pool all learn it: each drains the shared queue, then sees
//! the disconnect.
//!
//! A network transport delivers with [`QueueSender::deliver`], which may run the message on
//! the delivering thread instead (an [`InlineConsumer`]: a cheap node with nothing queued),
//! saving the wake-up of the consumer's thread.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::Duration;

use serde::{Deserialize, Serialize};

use crate::message::Message;
use crate::operator::SendError;

/// What a full queue does with a new message.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum Overflow {
    /// The producer waits: nothing is ever lost, and a slow consumer slows its producer.
    #[default]
    Block,
    /// The oldest queued message is dropped and counted: for live sensors, where fresh beats
    /// complete.
    DropOldest,
}

impl std::fmt::Display for Overflow {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Overflow::Block => "block",
            Overflow::DropOldest => "drop-oldest",
        })
    }
}

/// A consumer that can handle a message on the thread that delivers it.
///
/// Waking a sleeping thread costs tens of µs on a VM (the idle vCPU halts and is woken
/// through the hypervisor), more than a cheap operator needs for the message. The runtime
/// implements this for nodes where running on a transport's receive thread is safe (see
/// `runtime`); [`QueueSender::push`] tells it of every message queued, so it never runs one
/// ahead of those still queued.
pub trait InlineConsumer: Send + Sync {
    /// Handle `msg` now on this thread if the consumer is idle, cheap and has nothing
    /// queued; otherwise give it back (it is then queued).
    fn try_run(&self, msg: Message) -> Result<(), Message>;
    /// A message is about to be queued.
    fn will_queue(&self);
}

/// How long a blocked producer waits between looks at the stop flag.
const STOP_POLL: Duration = Duration::from_millis(20);

/// One upstream edge's handle on an input queue.
#[derive(Clone)]
pub struct QueueSender {
    tx: flume::Sender<Message>,
    /// Kept for drop-oldest, to take the oldest message out of a full queue.
    rx: Option<flume::Receiver<Message>>,
    drops: Arc<AtomicU64>,
    inline: Option<Arc<dyn InlineConsumer>>,
}

impl QueueSender {
    /// Hand `msg` to the consumer: run on this thread if the consumer allows it
    /// ([`InlineConsumer`]), else [`QueueSender::push`]. For transports whose receive thread
    /// may run a cheap consumer (not the in-process one: its producer has its own work).
    pub fn deliver(&self, msg: Message, give_up: &AtomicBool) -> Result<(), SendError> {
        match &self.inline {
            Some(c) => match c.try_run(msg) {
                Ok(()) => Ok(()),
                Err(msg) => self.push(msg, give_up),
            },
            None => self.push(msg, give_up),
        }
    }

    /// Put `msg` in the queue, following the queue's overflow policy. Returns `Stopped` only if
    /// a blocked send was interrupted by `give_up`. A consumer that is gone (it stopped) is
    /// not an error of the producer: the message is discarded.
    pub fn push(&self, msg: Message, give_up: &AtomicBool) -> Result<(), SendError> {
        if let Some(c) = &self.inline {
            c.will_queue();
        }
        match &self.rx {
            None => {
                // Room in the queue (the common case) needs no deadline, so no clock read.
                let mut msg = match self.tx.try_send(msg) {
                    Ok(()) | Err(flume::TrySendError::Disconnected(_)) => return Ok(()),
                    Err(flume::TrySendError::Full(m)) => m,
                };
                loop {
                    match self.tx.send_timeout(msg, STOP_POLL) {
                        Ok(()) => return Ok(()),
                        Err(flume::SendTimeoutError::Disconnected(_)) => return Ok(()),
                        Err(flume::SendTimeoutError::Timeout(m)) => {
                            if give_up.load(Ordering::Relaxed) {
                                return Err(SendError::Stopped);
                            }
                            msg = m;
                        }
                    }
                }
            }
            Some(rx) => {
                let mut msg = msg;
                loop {
                    match self.tx.try_send(msg) {
                        Ok(()) => return Ok(()),
                        Err(flume::TrySendError::Disconnected(_)) => return Ok(()),
                        Err(flume::TrySendError::Full(m)) => {
                            if rx.try_recv().is_ok() {
                                self.drops.fetch_add(1, Ordering::Relaxed);
                            }
                            msg = m;
                        }
                    }
                }
            }
        }
    }

    /// Free places in the queue now (a pool's job puller asks for that many jobs).
    pub fn room(&self) -> usize {
        self.tx
            .capacity()
            .map(|c| c.saturating_sub(self.tx.len()))
            .unwrap_or(usize::MAX)
    }

    /// Messages this edge has dropped so far.
    pub fn drops(&self) -> u64 {
        self.drops.load(Ordering::Relaxed)
    }
}

/// The queue of one input: make senders for its upstream edges, then hand the receiver to the
/// node's instances.
pub struct InputQueue {
    tx: flume::Sender<Message>,
    rx: flume::Receiver<Message>,
    overflow: Overflow,
    inline: Option<Arc<dyn InlineConsumer>>,
}

impl InputQueue {
    pub fn new(capacity: usize, overflow: Overflow) -> InputQueue {
        let (tx, rx) = flume::bounded(capacity.max(1));
        InputQueue {
            tx,
            rx,
            overflow,
            inline: None,
        }
    }

    /// Senders made from now on offer their messages to `consumer` first
    /// ([`QueueSender::deliver`]). Only for `block` queues: a dropped message would never be
    /// handled, and the consumer would wait for it forever before running one inline.
    pub fn with_inline(mut self, consumer: Arc<dyn InlineConsumer>) -> InputQueue {
        if self.overflow == Overflow::Block {
            self.inline = Some(consumer);
        }
        self
    }

    /// A sender for one upstream edge; `drops` counts what this edge loses to drop-oldest.
    pub fn sender(&self, drops: Arc<AtomicU64>) -> QueueSender {
        QueueSender {
            tx: self.tx.clone(),
            rx: (self.overflow == Overflow::DropOldest).then(|| self.rx.clone()),
            drops,
            inline: self.inline.clone(),
        }
    }

    /// The receiving end. The queue's own sender is dropped here, so the input ends exactly
    /// when every edge's sender is gone.
    pub fn into_receiver(self) -> flume::Receiver<Message> {
        self.rx
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::message::{Bytes, Header};

    fn msg(seq: u64) -> Message {
        Message {
            header: Header {
                stream: "a/b".into(),
                seq,
                timestamp_ns: 0,
                schema: "psi.RawBytes".into(),
                encoding: "x-psi-raw".into(),
            },
            body: Bytes::new(),
        }
    }

    #[test]
    fn drop_oldest_keeps_the_newest_and_counts() {
        let q = InputQueue::new(3, Overflow::DropOldest);
        let drops = Arc::new(AtomicU64::new(0));
        let s = q.sender(drops.clone());
        let rx = q.into_receiver();
        let stop = AtomicBool::new(false);
        for i in 0..10 {
            s.push(msg(i), &stop).unwrap();
        }
        drop(s);
        let seqs: Vec<u64> = rx.iter().map(|m| m.header.seq).collect();
        assert_eq!(seqs, vec![7, 8, 9]);
        assert_eq!(drops.load(Ordering::Relaxed), 7);
    }

    #[test]
    fn ends_when_every_sender_is_gone() {
        let q = InputQueue::new(4, Overflow::Block);
        let a = q.sender(Default::default());
        let b = q.sender(Default::default());
        let rx = q.into_receiver();
        let stop = AtomicBool::new(false);
        a.push(msg(0), &stop).unwrap();
        drop(a);
        assert!(rx.recv().is_ok());
        assert!(rx.try_recv().is_err() && !rx.is_disconnected());
        drop(b);
        assert!(rx.is_disconnected());
    }

    #[test]
    fn blocked_send_gives_up_on_stop() {
        let q = InputQueue::new(1, Overflow::Block);
        let s = q.sender(Default::default());
        let _rx = q.into_receiver();
        let stop = AtomicBool::new(false);
        s.push(msg(0), &stop).unwrap();
        stop.store(true, Ordering::Relaxed);
        assert!(matches!(s.push(msg(1), &stop), Err(SendError::Stopped)));
    }
}
