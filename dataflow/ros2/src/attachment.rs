//! The attachment rmw_zenoh puts on every sample (a subscriber drops a sample without one):
//! 33 bytes — the publisher's sequence number (i64, little endian, from 1), the source
//! timestamp (i64 ns since the Unix epoch, little endian), the GID's length (one LEB128 byte,
//! 16: zenoh-ext's serializer prefixes arrays) and the 16-byte GID.

/// A sample's attachment.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Attachment {
    pub sequence: i64,
    pub source_timestamp_ns: i64,
    pub gid: [u8; 16],
}

impl Attachment {
    pub fn encode(&self) -> [u8; 33] {
        let mut out = [0u8; 33];
        out[..8].copy_from_slice(&self.sequence.to_le_bytes());
        out[8..16].copy_from_slice(&self.source_timestamp_ns.to_le_bytes());
        out[16] = 16;
        out[17..].copy_from_slice(&self.gid);
        out
    }

    pub fn decode(b: &[u8]) -> Result<Attachment, String> {
        if b.len() != 33 || b[16] != 16 {
            return Err(format!(
                "an attachment of {} bytes (rmw_zenoh's is 33: sequence, timestamp, a 16-byte gid)",
                b.len()
            ));
        }
        let i64_at = |at: usize| {
            let mut v = [0u8; 8];
            v.copy_from_slice(&b[at..at + 8]);
            i64::from_le_bytes(v)
        };
        let mut gid = [0u8; 16];
        gid.copy_from_slice(&b[17..]);
        Ok(Attachment {
            sequence: i64_at(0),
            source_timestamp_ns: i64_at(8),
            gid,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_attachment_is_laid_out_as_rmw_zenoh_writes_it() {
        // rmw_zenoh's design doc and a computed example: seq 1, ts 1700000000123456789.
        let gid = [
            0xeb, 0x85, 0xfa, 0x88, 0x3b, 0x78, 0x46, 0xdc, 0x44, 0x8a, 0x45, 0x01, 0x89, 0x0a,
            0xd0, 0x62,
        ];
        let a = Attachment {
            sequence: 1,
            source_timestamp_ns: 1_700_000_000_123_456_789,
            gid,
        };
        let want = [
            0x01, 0, 0, 0, 0, 0, 0, 0, 0x15, 0xcd, 0x85, 0x3d, 0xfe, 0x9c, 0x97, 0x17, 0x10,
        ];
        let bytes = a.encode();
        assert_eq!(&bytes[..17], &want);
        assert_eq!(Attachment::decode(&bytes), Ok(a));
        assert!(Attachment::decode(&bytes[..32]).is_err());
    }
}
