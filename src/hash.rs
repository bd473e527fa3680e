//! FNV-1a, 64 bits: the one hash of the project, for the specimen files' content hash, the
//! engine checkpoint's fingerprints and a sweep point's scene in plan.json. It is not
//! cryptographic: it identifies data and guards against corruption, needs no dependency, and
//! hashes the paper-size specimen (~4 MB) in a few milliseconds.

/// The running state of one FNV-1a 64 hash.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Fnv1a64(pub u64);

impl Default for Fnv1a64 {
    fn default() -> Self {
        Self::new()
    }
}

impl Fnv1a64 {
    /// The offset basis.
    pub const fn new() -> Self {
        Fnv1a64(0xcbf2_9ce4_8422_2325)
    }

    pub fn bytes(&mut self, b: &[u8]) {
        for &x in b {
            self.0 = (self.0 ^ x as u64).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
}

/// FNV-1a 64 of `b` at once.
pub fn fnv1a64(b: &[u8]) -> u64 {
    let mut h = Fnv1a64::new();
    h.bytes(b);
    h.0
}

#[cfg(test)]
mod tests {
    /// The published FNV-1a 64 test vectors (IETF draft-eastlake-fnv): "" and "a".
    #[test]
    fn known_vectors() {
        assert_eq!(super::fnv1a64(b""), 0xcbf2_9ce4_8422_2325);
        assert_eq!(super::fnv1a64(b"a"), 0xaf63_dc4c_8601_ec8c);
    }
}
