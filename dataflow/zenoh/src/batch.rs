//! Small messages published back to back travel several to a zenoh sample.
//!
//! At 64 bytes a message costs zenoh far more than its bytes: routing, encoding and the
//! subscriber's callback run once per sample, and on the receiving side each sample is handed
//! to the consumer's thread. So a stream's publisher sends a message **on its own, at once**,
//! unless it follows the previous one within [`BURST_GAP`]: then it joins a batch, which goes
//! out when it holds [`MAX_MESSAGES`] messages or [`MAX_BYTES`] bytes, when a message that
//! travels alone comes (the batch goes first: order is kept), at end-of-stream, or at the
//! latest [`LINGER`] after its first message (a flusher thread, started on the stream's first
//! burst, sees to that). A message paced slower than the burst gap never waits; bodies over
//! [`MAX_BATCHED_BODY`] always travel alone, as they are (no copy).
//!
//! # Wire format of a batch
//!
//! Attachment: `PSIB`, then the number of messages (u32 LE). Payload: per message, the length
//! of its psi header (u32 LE), the header as [`crate::message::Message::to_wire`] writes it
//! with an empty body (`PSI1`…), the length of its body (u32 LE), the body. A single message
//! is a plain sample: payload = body, attachment = header.

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use zenoh::Wait;

use crate::incarnation::Producer;
use crate::message::{Bytes, HeaderTemplate, Message};

/// The attachment's first bytes on a sample that carries a batch.
pub(crate) const BATCH_MAGIC: &[u8; 4] = b"PSIB";
/// A message published within this long of the previous one on the stream joins a batch.
pub(crate) const BURST_GAP: Duration = Duration::from_micros(20);
/// The longest a message waits in a batch that is not full.
pub(crate) const LINGER: Duration = Duration::from_micros(100);
pub(crate) const MAX_MESSAGES: usize = 64;
pub(crate) const MAX_BYTES: usize = 16 * 1024;
/// Bodies larger than this travel alone.
pub(crate) const MAX_BATCHED_BODY: usize = 4 * 1024;

/// Appends one message to a batch payload.
fn append(payload: &mut Vec<u8>, header: impl FnOnce(&mut Vec<u8>), body: &[u8]) {
    let at = payload.len();
    payload.extend_from_slice(&[0; 4]);
    header(payload);
    let len = (payload.len() - at - 4) as u32;
    payload[at..at + 4].copy_from_slice(&len.to_le_bytes());
    payload.extend_from_slice(&(body.len() as u32).to_le_bytes());
    payload.extend_from_slice(body);
}

fn attachment(count: usize) -> Vec<u8> {
    let mut a = BATCH_MAGIC.to_vec();
    a.extend_from_slice(&(count as u32).to_le_bytes());
    a
}

/// Calls `each(header, body)` for the messages of a batch sample, in order; the bodies are
/// slices of `payload` (no copy).
pub(crate) fn decode(
    attachment: &[u8],
    payload: &Bytes,
    mut each: impl FnMut(&[u8], Bytes) -> Result<(), String>,
) -> Result<(), String> {
    let count = attachment
        .get(4..8)
        .filter(|_| attachment.starts_with(BATCH_MAGIC))
        .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]) as usize)
        .ok_or("bad batch attachment")?;
    let span = |at: usize| -> Result<(usize, usize), String> {
        let len = payload
            .get(at..at + 4)
            .map(|l| u32::from_le_bytes([l[0], l[1], l[2], l[3]]) as usize)
            .ok_or("truncated batch")?;
        let end = (at + 4)
            .checked_add(len)
            .filter(|&e| e <= payload.len())
            .ok_or("truncated batch")?;
        Ok((at + 4, end))
    };
    let (mut at, mut n) = (0usize, 0usize);
    while at < payload.len() {
        let (h0, h1) = span(at)?;
        let (b0, b1) = span(h1)?;
        n += 1;
        if n > count {
            break;
        }
        each(&payload[h0..h1], payload.slice(b0..b1))?;
        at = b1;
    }
    if n != count {
        return Err(format!("a batch of {count} messages holds {n}"));
    }
    Ok(())
}

struct State {
    /// Gone once end-of-stream is sent.
    publisher: Option<zenoh::pubsub::Publisher<'static>>,
    template: Option<HeaderTemplate>,
    /// The batch being filled, in its wire format, and how many messages it holds.
    pending: Vec<u8>,
    count: usize,
    first_pending: Instant,
    /// How long a batch waits for more before the flusher sends it ([`LINGER`]).
    linger: Duration,
    /// The previous message's header timestamp (the time it was published).
    last_publish_ns: u64,
    /// A send of the flusher that failed, reported by the next publish.
    error: Option<String>,
    closed: bool,
    flusher_started: bool,
    flusher_idle: bool,
    /// What was published, for the end-of-stream.
    sent: crate::eos::Sent,
    /// Who publishes: in every header's extension and in the end-of-stream.
    producer: Producer,
}

impl State {
    fn put(
        &self,
        payload: impl Into<zenoh::bytes::ZBytes>,
        attachment: Vec<u8>,
    ) -> Result<(), String> {
        match self.publisher.as_ref() {
            Some(p) => p
                .put(payload)
                .attachment(attachment)
                .wait()
                .map_err(|e| e.to_string()),
            None => Ok(()),
        }
    }

    fn flush(&mut self) -> Result<(), String> {
        match self.count {
            0 => Ok(()),
            1 => {
                // One message is a plain sample, as if it had never waited.
                let mut single = None;
                let all = Bytes::from(std::mem::take(&mut self.pending));
                self.count = 0;
                decode(&attachment(1), &all, |h, b| {
                    single = Some((h.to_vec(), b));
                    Ok(())
                })?;
                let (header, body) = single.unwrap_or_default();
                self.put(body, header)
            }
            n => {
                let payload =
                    std::mem::replace(&mut self.pending, Vec::with_capacity(MAX_BYTES + 1024));
                self.count = 0;
                self.put(payload, attachment(n))
            }
        }
    }
}
type Shared = Arc<(Mutex<State>, Condvar)>;

fn lock(shared: &Shared) -> MutexGuard<'_, State> {
    shared.0.lock().unwrap_or_else(|p| p.into_inner())
}

/// One stream's zenoh publisher, batching bursts of small messages.
pub(crate) struct BatchingPublisher {
    shared: Shared,
}

impl BatchingPublisher {
    pub(crate) fn new(
        publisher: zenoh::pubsub::Publisher<'static>,
        producer: Producer,
    ) -> BatchingPublisher {
        BatchingPublisher::with_linger(publisher, producer, LINGER)
    }

    /// With another linger than [`LINGER`] (tests: a loaded machine can let 100 µs pass
    /// between two publishes of one burst).
    pub(crate) fn with_linger(
        publisher: zenoh::pubsub::Publisher<'static>,
        producer: Producer,
        linger: Duration,
    ) -> BatchingPublisher {
        let state = State {
            publisher: Some(publisher),
            template: None,
            pending: Vec::new(),
            count: 0,
            first_pending: Instant::now(),
            linger,
            last_publish_ns: 0,
            error: None,
            closed: false,
            flusher_started: false,
            flusher_idle: false,
            sent: Default::default(),
            producer,
        };
        BatchingPublisher {
            shared: Arc::new((Mutex::new(state), Condvar::new())),
        }
    }

    /// Send `msg`, at once or in a batch (see the module docs). An error is zenoh's reason.
    pub(crate) fn publish(&self, msg: &Message) -> Result<(), String> {
        let mut guard = lock(&self.shared);
        let s = &mut *guard;
        if let Some(e) = s.error.take() {
            return Err(e);
        }
        if s.publisher.is_none() {
            return Ok(());
        }
        s.sent.record(msg.header.seq);
        if !s.template.as_ref().is_some_and(|t| t.fits(&msg.header)) {
            s.template = Some(
                HeaderTemplate::with_extension(&msg.header, &s.producer.encode())
                    .map_err(|e| e.to_string())?,
            );
        }
        let Some(template) = s.template.as_ref() else {
            return Ok(());
        };
        // The header's timestamp is the time of publishing (one clock read for both).
        let t = msg.header.timestamp_ns;
        let burst = t.wrapping_sub(s.last_publish_ns) < BURST_GAP.as_nanos() as u64;
        s.last_publish_ns = t;
        if !burst || msg.body.len() > MAX_BATCHED_BODY {
            let header = template.encode(&msg.header);
            s.flush()?;
            // The body goes as it is (zenoh takes `Bytes` without copying).
            return s.put(msg.body.clone(), header);
        }
        append(
            &mut s.pending,
            |out| template.encode_into(&msg.header, out),
            &msg.body,
        );
        s.count += 1;
        if s.count == 1 {
            s.first_pending = Instant::now();
            if !s.flusher_started {
                s.flusher_started = true;
                drop(guard);
                self.start_flusher();
                return Ok(());
            } else if s.flusher_idle {
                self.shared.1.notify_one();
            }
        }
        if s.count >= MAX_MESSAGES || s.pending.len() >= MAX_BYTES {
            s.flush()?;
        }
        Ok(())
    }

    /// Send what is pending, then end-of-stream; later publishes are ignored.
    pub(crate) fn finish(&self) -> Result<(), String> {
        let mut s = lock(&self.shared);
        let flushed = s.flush();
        let deleted = match s.publisher.take() {
            Some(p) => p
                .delete()
                .attachment(s.sent.end(s.producer.incarnation).encode())
                .wait()
                .map_err(|e| e.to_string()),
            None => Ok(()),
        };
        s.closed = true;
        self.shared.1.notify_all();
        match s.error.take() {
            Some(e) => Err(e),
            None => flushed.and(deleted),
        }
    }

    fn start_flusher(&self) {
        let shared = self.shared.clone();
        let spawned = std::thread::Builder::new()
            .name("psi-zenoh-batch".into())
            .spawn(move || {
                let mut s = lock(&shared);
                while !s.closed {
                    if s.pending.is_empty() {
                        s.flusher_idle = true;
                        s = shared.1.wait(s).unwrap_or_else(|p| p.into_inner());
                        s.flusher_idle = false;
                        continue;
                    }
                    let due = s.first_pending + s.linger;
                    let now = Instant::now();
                    if now >= due {
                        if let Err(e) = s.flush() {
                            s.error.get_or_insert(e);
                        }
                    } else {
                        s = shared
                            .1
                            .wait_timeout(s, due - now)
                            .unwrap_or_else(|p| p.into_inner())
                            .0;
                    }
                }
            });
        if let Err(e) = spawned {
            // No flusher: send every message at once from now on.
            tracing::warn!(
                "cannot start a zenoh batch flusher ({e}); messages travel one per sample"
            );
            lock(&self.shared)
                .error
                .get_or_insert(format!("cannot start a batch flusher: {e}"));
        }
    }
}

impl Drop for BatchingPublisher {
    fn drop(&mut self) {
        lock(&self.shared).closed = true;
        self.shared.1.notify_all();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn batch(entries: &[(Vec<u8>, Bytes)]) -> (Bytes, Vec<u8>) {
        let mut payload = Vec::new();
        for (h, b) in entries {
            append(&mut payload, |out| out.extend_from_slice(h), b);
        }
        (Bytes::from(payload), attachment(entries.len()))
    }

    fn decoded(attachment: &[u8], payload: &Bytes) -> Result<Vec<(Vec<u8>, Bytes)>, String> {
        let mut out = Vec::new();
        decode(attachment, payload, |h, b| {
            out.push((h.to_vec(), b));
            Ok(())
        })?;
        Ok(out)
    }

    #[test]
    fn a_batch_decodes_to_its_messages_in_order_with_bodies_unchanged() {
        let entries: Vec<(Vec<u8>, Bytes)> = (0..5u8)
            .map(|i| {
                (
                    vec![b'P', b'S', b'I', b'1', i],
                    Bytes::from(vec![i; i as usize * 3]),
                )
            })
            .collect();
        let (payload, attachment) = batch(&entries);
        assert_eq!(decoded(&attachment, &payload).unwrap(), entries);
    }

    #[test]
    fn a_truncated_or_miscounted_batch_is_an_error() {
        let entries = vec![(b"PSI1h".to_vec(), Bytes::from_static(b"body")); 3];
        let (payload, att) = batch(&entries);
        let cut = payload.slice(..payload.len() - 2);
        assert_eq!(decoded(&att, &cut), Err("truncated batch".to_string()));
        assert_eq!(
            decoded(&attachment(4), &payload),
            Err("a batch of 4 messages holds 3".to_string())
        );
        assert_eq!(
            decoded(&attachment(2), &payload),
            Err("a batch of 2 messages holds 3".to_string())
        );
        assert_eq!(
            decoded(b"PSI1xxxx", &payload),
            Err("bad batch attachment".to_string())
        );
    }

    /// What a subscriber saw: a plain message (seq, body length), a batch (its seqs), or the end.
    #[derive(Debug, PartialEq)]
    enum Seen {
        One(u64, usize),
        Batch(Vec<u64>),
        End,
    }

    #[test]
    fn bursts_travel_batched_and_flushed_after_the_linger_while_paced_and_large_messages_go_alone()
    {
        use crate::graph::ZenohSettings;
        use crate::message::{Header, HeaderDecoder};
        use crate::{ZenohOverrides, session_config};
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let ep = format!("tcp/127.0.0.1:{port}");
        let open = |listen: Vec<String>, connect: Vec<String>| {
            let o = ZenohOverrides {
                listen,
                connect,
                ..Default::default()
            };
            zenoh::open(
                session_config(&ZenohSettings::default(), &o, std::path::Path::new(".")).unwrap(),
            )
            .wait()
            .unwrap()
        };
        let sub_session = open(vec![ep.clone()], vec![]);
        let pub_session = open(vec![], vec![ep]);
        let seen = Arc::new(Mutex::new(Vec::new()));
        let s2 = seen.clone();
        let mut headers = HeaderDecoder::default();
        let _sub = sub_session
            .declare_subscriber("psi-test/batch/src/out")
            .callback_mut(move |sample| {
                let att = sample
                    .attachment()
                    .map(|a| a.to_bytes().into_owned())
                    .unwrap_or_default();
                let payload = Bytes::from(sample.payload().to_bytes().into_owned());
                let item = match sample.kind() {
                    zenoh::sample::SampleKind::Delete => Seen::End,
                    _ if att.starts_with(BATCH_MAGIC) => {
                        let mut seqs = Vec::new();
                        decode(&att, &payload, |h, _| {
                            seqs.push(headers.decode(h).map_err(|e| e.to_string())?.seq);
                            Ok(())
                        })
                        .unwrap();
                        Seen::Batch(seqs)
                    }
                    _ => Seen::One(headers.decode(&att).unwrap().seq, payload.len()),
                };
                s2.lock().unwrap().push(item);
            })
            .wait()
            .unwrap();
        let publisher = pub_session
            .declare_publisher("psi-test/batch/src/out")
            .wait()
            .unwrap();
        let deadline = Instant::now() + Duration::from_secs(10);
        while !publisher.matching_status().wait().unwrap().matching() {
            assert!(Instant::now() < deadline, "the subscriber never matched");
            std::thread::sleep(Duration::from_millis(10));
        }
        let wait_for = |n: usize| {
            let deadline = Instant::now() + Duration::from_secs(10);
            while seen.lock().unwrap().len() < n && Instant::now() < deadline {
                std::thread::sleep(Duration::from_millis(5));
            }
        };
        // A linger long enough that no scheduling delay of a loaded machine splits the burst
        // below (at 100 µs one did, in CI); the flusher still sends its tail after it.
        let producer = Producer {
            incarnation: 1,
            replayable: true,
        };
        let batching =
            BatchingPublisher::with_linger(publisher, producer, Duration::from_millis(300));
        // Timestamps say when each was published: 1 µs apart is a burst, 10 ms apart is not.
        let msg = |seq: u64, t_us: u64, size: usize| Message {
            header: Header {
                stream: "src/out".into(),
                seq,
                timestamp_ns: 1_000_000_000 + t_us * 1000,
                schema: "psi.RawBytes".into(),
                encoding: "x-psi-raw".into(),
            },
            body: Bytes::from(vec![seq as u8; size]),
        };
        for (seq, t) in [(0, 0), (1, 1), (2, 2)] {
            batching.publish(&msg(seq, t, 64)).unwrap();
        }
        // Nothing more comes: the flusher sends the burst's tail after the linger.
        wait_for(2);
        batching.publish(&msg(3, 10_000, 64)).unwrap();
        batching.publish(&msg(4, 10_001, 64)).unwrap();
        batching.publish(&msg(5, 10_002, 8 * 1024)).unwrap();
        batching.publish(&msg(6, 10_003, 64)).unwrap();
        batching.finish().unwrap();
        wait_for(7);
        assert_eq!(
            *seen.lock().unwrap(),
            vec![
                Seen::One(0, 64),
                Seen::Batch(vec![1, 2]),
                Seen::One(3, 64),
                Seen::One(4, 64),
                Seen::One(5, 8192),
                Seen::One(6, 64),
                Seen::End
            ]
        );
    }
}
