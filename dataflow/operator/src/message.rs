//! Messages: a small header and an encoded body, encoded once by the producer.
//!
//! The body is a [`Bytes`]: every in-process subscriber of a stream gets the same buffer (a
//! reference count, not a copy), and the same bytes go to a network transport or a recorder.
//! Consumers always decode from these bytes, so in-process tests exercise the real codecs.
//!
//! # Wire format
//!
//! Transports that carry messages between processes use [`Message::to_wire`] /
//! [`Message::from_wire`]; all integers little-endian:
//!
//! ```text
//! "PSI1" | header_len: u32 | stream_len: u16 | stream | seq: u64 | timestamp_ns: u64
//!        | schema_len: u16 | schema | encoding_len: u8 | encoding | body (rest of the frame)
//! ```
//!
//! `header_len` counts the bytes from `stream_len` to the end of the header, so a reader can
//! skip fields added later. A transport may add such fields, its *header extension*, after
//! `encoding` ([`Message::to_wire_with_extension`], [`HeaderDecoder::decode_with_extension`]):
//! the zenoh transport puts the producer's incarnation there.

use std::borrow::Cow;
use std::fmt;
use std::sync::Arc;
use std::sync::OnceLock;
use std::time::{Instant, SystemTime, UNIX_EPOCH};

pub use bytes::Bytes;

/// What a message carries besides its body.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Header {
    /// The stream: `<node>/<output>` of the producer.
    pub stream: Arc<str>,
    /// Position in the stream, from 0, without gaps at the producer.
    pub seq: u64,
    /// Nanoseconds since the Unix epoch when the producer sent it.
    pub timestamp_ns: u64,
    /// Schema name of the body, e.g. `psi.msgs.ObjectTrack` or `foxglove.RawImage`.
    pub schema: Arc<str>,
    /// Body encoding, using MCAP's message-encoding names (`json`, `protobuf`, …).
    pub encoding: Arc<str>,
}

/// A header plus an encoded body. Cloning is cheap (reference counts).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Message {
    pub header: Header,
    pub body: Bytes,
}

/// A schema definition, as MCAP records it (`encoding` is MCAP's schema encoding:
/// `jsonschema`, `protobuf`, or empty for self-describing bodies).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SchemaDef {
    pub name: &'static str,
    pub encoding: &'static str,
    pub data: Cow<'static, [u8]>,
}

impl SchemaDef {
    /// No schema (opaque or self-describing bodies).
    pub fn none() -> SchemaDef {
        SchemaDef {
            name: "",
            encoding: "",
            data: Cow::Borrowed(b""),
        }
    }
}

/// Failure to decode a body (or a wire frame).
#[derive(Debug, thiserror::Error)]
pub enum DecodeError {
    #[error("expected a `{expected}` message, got `{found}`")]
    SchemaMismatch {
        expected: &'static str,
        found: String,
    },
    #[error("malformed `{schema}` body: {reason}")]
    Malformed {
        schema: &'static str,
        reason: String,
    },
    #[error("malformed wire frame: {0}")]
    Wire(&'static str),
}

/// A header that cannot be written in the wire format.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    #[error("a {field} of {len} bytes does not fit the psi header (at most {max})")]
    FieldTooLong {
        field: &'static str,
        len: usize,
        max: usize,
    },
}

/// A type that can travel on a stream.
///
/// The schema name is what graph validation compares between an output and the input it
/// feeds, so it must name exactly one layout.
pub trait Payload: Sized + Send + 'static {
    /// Schema name, e.g. `psi.msgs.ObjectTrack`.
    const SCHEMA: &'static str;
    /// MCAP message encoding of the body (`json`, `protobuf`, or `x-psi-raw` for opaque bytes).
    const ENCODING: &'static str;
    /// The schema, for recorders and for clients in other languages.
    fn schema() -> SchemaDef;
    /// Append the encoded body to `out`.
    fn encode(&self, out: &mut Vec<u8>);
    /// Decode a body. Large payloads may keep slices of `body` instead of copying.
    fn decode(body: &Bytes) -> Result<Self, DecodeError>;
}

/// Opaque bytes; the payload of benchmarks and of operators that pass data through.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RawBytes(pub Bytes);

impl Payload for RawBytes {
    const SCHEMA: &'static str = "psi.RawBytes";
    const ENCODING: &'static str = "x-psi-raw";
    fn schema() -> SchemaDef {
        SchemaDef {
            name: Self::SCHEMA,
            encoding: "",
            data: Cow::Borrowed(b""),
        }
    }
    fn encode(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(&self.0);
    }
    fn decode(body: &Bytes) -> Result<Self, DecodeError> {
        Ok(RawBytes(body.clone()))
    }
}

impl Message {
    /// Decode the body as `T`, checking the schema name first.
    pub fn decode<T: Payload>(&self) -> Result<T, DecodeError> {
        if &*self.header.schema != T::SCHEMA {
            return Err(DecodeError::SchemaMismatch {
                expected: T::SCHEMA,
                found: self.header.schema.to_string(),
            });
        }
        T::decode(&self.body)
    }

    /// Encode header and body into one frame (see the module docs for the layout). A field
    /// longer than its length can say (a stream name of 64 KiB, an encoding name of 256
    /// bytes) is refused, never truncated.
    pub fn to_wire(&self) -> Result<Vec<u8>, EncodeError> {
        self.to_wire_with_extension(&[])
    }

    /// [`Message::to_wire`] with `extension` after the header's fields (counted in
    /// `header_len`, so readers that know nothing of it skip it).
    pub fn to_wire_with_extension(&self, extension: &[u8]) -> Result<Vec<u8>, EncodeError> {
        let h = &self.header;
        let long = |field: &'static str, len: usize, max: usize| {
            (len > max).then_some(EncodeError::FieldTooLong { field, len, max })
        };
        if let Some(e) = long("stream name", h.stream.len(), u16::MAX as usize)
            .or_else(|| long("schema name", h.schema.len(), u16::MAX as usize))
            .or_else(|| long("encoding name", h.encoding.len(), u8::MAX as usize))
            .or_else(|| long("header extension", extension.len(), u16::MAX as usize))
        {
            return Err(e);
        }
        let header_len = 2
            + h.stream.len()
            + 8
            + 8
            + 2
            + h.schema.len()
            + 1
            + h.encoding.len()
            + extension.len();
        let mut out = Vec::with_capacity(8 + header_len + self.body.len());
        out.extend_from_slice(b"PSI1");
        out.extend_from_slice(&(header_len as u32).to_le_bytes());
        out.extend_from_slice(&(h.stream.len() as u16).to_le_bytes());
        out.extend_from_slice(h.stream.as_bytes());
        out.extend_from_slice(&h.seq.to_le_bytes());
        out.extend_from_slice(&h.timestamp_ns.to_le_bytes());
        out.extend_from_slice(&(h.schema.len() as u16).to_le_bytes());
        out.extend_from_slice(h.schema.as_bytes());
        out.push(h.encoding.len() as u8);
        out.extend_from_slice(h.encoding.as_bytes());
        out.extend_from_slice(extension);
        out.extend_from_slice(&self.body);
        Ok(out)
    }

    /// Decode a frame made by [`Message::to_wire`]; the body is a slice of `frame`, not a copy.
    pub fn from_wire(frame: Bytes) -> Result<Message, DecodeError> {
        let (fields, _, body_start) = HeaderFields::parse(&frame)?;
        if body_start > frame.len() {
            return Err(DecodeError::Wire("header length does not match its fields"));
        }
        let header = Header {
            stream: fields.stream.into(),
            seq: fields.seq,
            timestamp_ns: fields.timestamp_ns,
            schema: fields.schema.into(),
            encoding: fields.encoding.into(),
        };
        Ok(Message {
            header,
            body: frame.slice(body_start..),
        })
    }
}

/// The wire encoding of one stream's headers, which differ only in sequence number and
/// timestamp: encode once, then copy and patch those two fields per message (no string
/// copies, no reference-count traffic on the hot path).
pub struct HeaderTemplate {
    of: Header,
    wire: Vec<u8>,
}

impl HeaderTemplate {
    pub fn new(header: &Header) -> Result<HeaderTemplate, EncodeError> {
        HeaderTemplate::with_extension(header, &[])
    }

    /// A template whose headers carry `extension` (see [`Message::to_wire_with_extension`]).
    pub fn with_extension(
        header: &Header,
        extension: &[u8],
    ) -> Result<HeaderTemplate, EncodeError> {
        let wire = Message {
            header: header.clone(),
            body: Bytes::new(),
        }
        .to_wire_with_extension(extension)?;
        Ok(HeaderTemplate {
            of: header.clone(),
            wire,
        })
    }

    /// Whether `header` has this template's stream, schema and encoding.
    pub fn fits(&self, header: &Header) -> bool {
        let same = |a: &Arc<str>, b: &Arc<str>| Arc::ptr_eq(a, b) || a == b;
        same(&self.of.stream, &header.stream)
            && same(&self.of.schema, &header.schema)
            && same(&self.of.encoding, &header.encoding)
    }

    /// The encoded header (as [`Message::to_wire`] would write it, without a body).
    pub fn encode(&self, header: &Header) -> Vec<u8> {
        let mut out = Vec::with_capacity(self.wire.len());
        self.encode_into(header, &mut out);
        out
    }

    /// [`HeaderTemplate::encode`], appended to `out` (no allocation of its own).
    pub fn encode_into(&self, header: &Header, out: &mut Vec<u8>) {
        let start = out.len();
        out.extend_from_slice(&self.wire);
        let at = start + 10 + self.of.stream.len();
        out[at..at + 8].copy_from_slice(&header.seq.to_le_bytes());
        out[at + 8..at + 16].copy_from_slice(&header.timestamp_ns.to_le_bytes());
    }

    /// The encoded header's length.
    pub fn encoded_len(&self) -> usize {
        self.wire.len()
    }
}

/// The header fields of a wire frame, borrowed from it.
struct HeaderFields<'a> {
    stream: &'a str,
    seq: u64,
    timestamp_ns: u64,
    schema: &'a str,
    encoding: &'a str,
}

impl<'a> HeaderFields<'a> {
    /// The fields, where the header's extension starts, and where the body starts.
    fn parse(frame: &'a [u8]) -> Result<(HeaderFields<'a>, usize, usize), DecodeError> {
        let mut r = Reader { buf: frame, pos: 0 };
        if r.take(4)? != b"PSI1" {
            return Err(DecodeError::Wire("bad magic (not a psi message)"));
        }
        let header_len = u32::from_le_bytes(r.array()?) as usize;
        let header_start = r.pos;
        let stream_len = u16::from_le_bytes(r.array()?) as usize;
        let stream = r.str(stream_len)?;
        let seq = u64::from_le_bytes(r.array()?);
        let timestamp_ns = u64::from_le_bytes(r.array()?);
        let schema_len = u16::from_le_bytes(r.array()?) as usize;
        let schema = r.str(schema_len)?;
        let encoding_len = r.take(1)?[0] as usize;
        let encoding = r.str(encoding_len)?;
        if r.pos > header_start + header_len {
            return Err(DecodeError::Wire("header length does not match its fields"));
        }
        Ok((
            HeaderFields {
                stream,
                seq,
                timestamp_ns,
                schema,
                encoding,
            },
            r.pos,
            header_start + header_len,
        ))
    }
}

/// Decodes headers of one stream, reusing the previous header's shared strings when they are
/// unchanged (they always are on one stream): no allocation per message for them.
#[derive(Default)]
pub struct HeaderDecoder {
    last: Option<Header>,
    /// The previous header's encoding (the body left out).
    last_wire: Vec<u8>,
    /// Where the previous header's extension starts in `last_wire`.
    last_extension: usize,
}

impl HeaderDecoder {
    /// Decode the header of a frame made by [`Message::to_wire`] (its body is ignored).
    pub fn decode(&mut self, frame: &[u8]) -> Result<Header, DecodeError> {
        self.decode_with_extension(frame).map(|(h, _)| h)
    }

    /// [`HeaderDecoder::decode`], and the header's extension (empty when it has none).
    pub fn decode_with_extension<'f>(
        &mut self,
        frame: &'f [u8],
    ) -> Result<(Header, &'f [u8]), DecodeError> {
        // Fast path: the same stream, schema and encoding as the previous header, byte for
        // byte (always, on one stream) — only the sequence number and timestamp to read.
        if let Some(last) = &self.last {
            let n = self.last_wire.len();
            let at = 10 + last.stream.len();
            if frame.len() >= n
                && frame[..at] == self.last_wire[..at]
                && frame[at + 16..n] == self.last_wire[at + 16..]
            {
                let field =
                    |i: usize| u64::from_le_bytes(frame[i..i + 8].try_into().unwrap_or([0; 8]));
                return Ok((
                    Header {
                        seq: field(at),
                        timestamp_ns: field(at + 8),
                        ..last.clone()
                    },
                    &frame[self.last_extension..n],
                ));
            }
        }
        let (f, extension, body_start) = HeaderFields::parse(frame)?;
        let reuse = |old: Option<&Arc<str>>, new: &str| match old {
            Some(o) if &**o == new => o.clone(),
            _ => Arc::<str>::from(new),
        };
        let last = self.last.as_ref();
        let header = Header {
            stream: reuse(last.map(|h| &h.stream), f.stream),
            seq: f.seq,
            timestamp_ns: f.timestamp_ns,
            schema: reuse(last.map(|h| &h.schema), f.schema),
            encoding: reuse(last.map(|h| &h.encoding), f.encoding),
        };
        self.last = Some(header.clone());
        self.last_wire.clear();
        let end = body_start.min(frame.len());
        self.last_wire.extend_from_slice(&frame[..end]);
        self.last_extension = extension.min(end);
        Ok((header, &frame[extension.min(end)..end]))
    }
}

struct Reader<'a> {
    buf: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], DecodeError> {
        let end = self
            .pos
            .checked_add(n)
            .filter(|&e| e <= self.buf.len())
            .ok_or(DecodeError::Wire("truncated"))?;
        let s = &self.buf[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn array<const N: usize>(&mut self) -> Result<[u8; N], DecodeError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }
    fn str(&mut self, n: usize) -> Result<&'a str, DecodeError> {
        std::str::from_utf8(self.take(n)?)
            .map_err(|_| DecodeError::Wire("header text is not UTF-8"))
    }
}

impl fmt::Display for Header {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "message #{} of stream `{}`", self.seq, self.stream)
    }
}

/// Wall-clock nanoseconds since the Unix epoch, from a monotonic clock anchored once per process
/// (so timestamps never go backwards within a run).
pub fn now_ns() -> u64 {
    static ANCHOR: OnceLock<(Instant, u64)> = OnceLock::new();
    let (t0, wall0) = ANCHOR.get_or_init(|| {
        let wall = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_nanos() as u64)
            .unwrap_or(0);
        (Instant::now(), wall)
    });
    wall0 + t0.elapsed().as_nanos() as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msg(body: &'static [u8]) -> Message {
        Message {
            header: Header {
                stream: "demo/tracks".into(),
                seq: 42,
                timestamp_ns: 1_700_000_000_000_000_000,
                schema: "psi.RawBytes".into(),
                encoding: "x-psi-raw".into(),
            },
            body: Bytes::from_static(body),
        }
    }

    #[test]
    fn wire_round_trip() {
        let m = msg(b"hello");
        let back = Message::from_wire(Bytes::from(m.to_wire().unwrap())).unwrap();
        assert_eq!(back, m);
        assert_eq!(
            back.decode::<RawBytes>().unwrap().0,
            Bytes::from_static(b"hello")
        );
    }

    #[test]
    fn a_field_too_long_for_its_length_is_refused_not_truncated() {
        let mut m = msg(b"x");
        m.header.stream = "s".repeat(70_000).into();
        assert!(matches!(
            m.to_wire(),
            Err(EncodeError::FieldTooLong {
                field: "stream name",
                len: 70_000,
                ..
            })
        ));
        let mut m = msg(b"x");
        m.header.encoding = "e".repeat(300).into();
        assert!(m.to_wire().is_err() && HeaderTemplate::new(&m.header).is_err());
        assert!(msg(b"x").to_wire_with_extension(&[0; 70_000]).is_err());
    }

    #[test]
    fn an_extension_round_trips_and_is_skipped_by_plain_readers() {
        let m = msg(b"body");
        let wire = m.to_wire_with_extension(&[1, 2, 3]).unwrap();
        assert_eq!(Message::from_wire(Bytes::from(wire.clone())).unwrap(), m);
        let mut d = HeaderDecoder::default();
        for _ in 0..2 {
            // Slow path, then the fast path of an unchanged header.
            let (h, ext) = d.decode_with_extension(&wire).unwrap();
            assert_eq!((h, ext), (m.header.clone(), &[1u8, 2, 3][..]));
        }
        let plain = m.to_wire().unwrap();
        let (_, ext) = d.decode_with_extension(&plain).unwrap();
        assert!(ext.is_empty());
    }

    #[test]
    fn wire_rejects_garbage_and_truncation() {
        assert!(Message::from_wire(Bytes::from_static(b"nope")).is_err());
        let wire = msg(b"").to_wire().unwrap();
        for cut in 0..wire.len() {
            assert!(
                Message::from_wire(Bytes::copy_from_slice(&wire[..cut])).is_err(),
                "cut at {cut}"
            );
        }
    }

    #[test]
    fn header_decoder_reuses_strings_and_matches_from_wire() {
        let mut d = HeaderDecoder::default();
        let a = msg(b"x");
        let mut b = msg(b"y");
        b.header.seq = 43;
        let ha = d.decode(&a.to_wire().unwrap()).unwrap();
        let hb = d.decode(&b.to_wire().unwrap()).unwrap();
        assert_eq!(ha, a.header);
        assert_eq!(hb, b.header);
        assert!(
            Arc::ptr_eq(&ha.stream, &hb.stream),
            "no new allocation for an unchanged stream name"
        );
        // After a header of the same stream, a changed timestamp or schema still decodes
        // exactly (the fast path compares everything but seq and timestamp).
        let mut c = msg(b"z");
        c.header.timestamp_ns += 7;
        c.header.seq = u64::MAX;
        assert_eq!(d.decode(&c.to_wire().unwrap()).unwrap(), c.header);
        c.header.schema = "psi.Another".into();
        assert_eq!(d.decode(&c.to_wire().unwrap()).unwrap(), c.header);
        c.header.schema = "psi.Anothes".into();
        assert_eq!(d.decode(&c.to_wire().unwrap()).unwrap(), c.header);
        assert!(d.decode(b"PSI1\x01").is_err());
    }

    #[test]
    fn header_template_encodes_like_to_wire() {
        let a = msg(b"");
        let t = HeaderTemplate::new(&a.header).unwrap();
        let mut b = msg(b"");
        b.header.seq = u64::MAX - 3;
        b.header.timestamp_ns = 12345;
        assert!(t.fits(&b.header));
        assert_eq!(t.encode(&b.header), b.to_wire().unwrap());
        b.header.schema = "psi.Other".into();
        assert!(!t.fits(&b.header));
    }

    #[test]
    fn decode_checks_schema() {
        let mut m = msg(b"x");
        m.header.schema = "psi.Other".into();
        assert!(matches!(
            m.decode::<RawBytes>(),
            Err(DecodeError::SchemaMismatch { .. })
        ));
    }

    #[test]
    fn clock_is_monotonic() {
        let a = now_ns();
        let b = now_ns();
        assert!(b >= a && a > 1_600_000_000_000_000_000);
    }
}
