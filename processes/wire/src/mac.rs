//! The v2 link's cryptography: HMAC-SHA256 tags and the keys they use.
//!
//! * The **link key** ([`crate::key::LinkKey`]) is the 32-byte pre-shared secret of one robot
//!   link; it never goes on the wire.
//! * The **hello key** is HMAC(link key, [`HELLO_LABEL`]): it tags the handshake's hellos.
//! * A **session key** is HMAC(link key, [`SESSION_LABEL`] ‖ robot id ‖ initiator nonce ‖
//!   responder nonce), so each handshake, with both sides' fresh nonces, gives a key no earlier
//!   session had. Its public **id** is the first 8 bytes of HMAC(session key, [`ID_LABEL`]).
//! * Neither tags a packet itself: each is split into one key per **direction**
//!   ([`DirectedKeys`]: HMAC(key, [`I2R_LABEL`]) for the initiator's packets, HMAC(key,
//!   [`R2I_LABEL`]) for the responder's), so a packet sent back to its sender (a reflection)
//!   does not verify there.
//!
//! Tags are HMAC-SHA256 truncated to [`TAG_LEN`] (16) bytes and compared in constant time
//! (`hmac`'s `verify_truncated_left`). Why HMAC-SHA256 (and not BLAKE3 or an AEAD):
//! docs/DECISIONS.md, "The robot link's MAC". A [`MacKey`] holds the HMAC state after the key
//! block, so a tag costs the message's compressions and two more, and nothing allocates.

use crate::protocol::TAG_LEN;
use hmac::{Hmac, Mac};
use sha2::Sha256;

/// Domain label of the hello key.
pub const HELLO_LABEL: &[u8] = b"cb-wire v2 hello key";
/// Domain label of a session key.
pub const SESSION_LABEL: &[u8] = b"cb-wire v2 session key";
/// Domain label of a session's public id.
pub const ID_LABEL: &[u8] = b"cb-wire v2 session id";
/// Domain label of the key of the initiator's (the bridge's) packets.
pub const I2R_LABEL: &[u8] = b"cb-wire v2 initiator to responder";
/// Domain label of the key of the responder's (the robot's) packets.
pub const R2I_LABEL: &[u8] = b"cb-wire v2 responder to initiator";

type HmacSha256 = Hmac<Sha256>;

/// A key ready to tag and verify (the HMAC state after its key block).
#[derive(Clone)]
pub struct MacKey(HmacSha256);

impl core::fmt::Debug for MacKey {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("MacKey(..)")
    }
}

fn hmac(key: &[u8], parts: &[&[u8]]) -> [u8; 32] {
    // HMAC takes a key of any length: `new_from_slice` cannot fail.
    let mut m = match HmacSha256::new_from_slice(key) {
        Ok(m) => m,
        Err(_) => unreachable!("HMAC accepts every key length"),
    };
    for p in parts {
        m.update(p);
    }
    m.finalize().into_bytes().into()
}

impl MacKey {
    /// The key `secret` (32 bytes).
    pub fn new(secret: &[u8; 32]) -> Self {
        match HmacSha256::new_from_slice(secret) {
            Ok(m) => Self(m),
            Err(_) => unreachable!("HMAC accepts every key length"),
        }
    }

    /// The 16-byte tag of `msg`.
    pub fn tag(&self, msg: &[u8]) -> [u8; TAG_LEN] {
        let mut m = self.0.clone();
        m.update(msg);
        let full = m.finalize().into_bytes();
        let mut out = [0u8; TAG_LEN];
        out.copy_from_slice(&full[..TAG_LEN]);
        out
    }

    /// Whether `tag` is the tag of `msg`, compared in constant time.
    pub fn verify(&self, msg: &[u8], tag: &[u8]) -> bool {
        if tag.len() != TAG_LEN {
            return false;
        }
        let mut m = self.0.clone();
        m.update(msg);
        m.verify_truncated_left(tag).is_ok()
    }
}

/// HMAC-SHA256 under `key` of the parts, concatenated (a cookie).
pub fn keyed(key: &[u8; 32], parts: &[&[u8]]) -> [u8; 32] {
    hmac(key, parts)
}

/// SHA-256-based digest of the parts (HMAC under a fixed label): a secret of last resort.
pub fn hash(parts: &[&[u8]]) -> [u8; 32] {
    hmac(b"cb-wire v2 digest", parts)
}

/// A key split by direction: one tags what the initiator sends, the other what the responder
/// sends.
#[derive(Clone, Debug)]
pub struct DirectedKeys {
    /// Tags the initiator's (the bridge's) packets.
    pub i2r: MacKey,
    /// Tags the responder's (the robot's) packets.
    pub r2i: MacKey,
}

impl DirectedKeys {
    /// The two directions' keys of `secret`.
    pub fn of(secret: &[u8; 32]) -> Self {
        Self {
            i2r: MacKey::new(&hmac(secret, &[I2R_LABEL])),
            r2i: MacKey::new(&hmac(secret, &[R2I_LABEL])),
        }
    }

    /// The key of what this end sends (`initiator`: it is the initiator).
    pub fn sending(&self, initiator: bool) -> &MacKey {
        if initiator {
            &self.i2r
        } else {
            &self.r2i
        }
    }

    /// The key of what this end receives.
    pub fn receiving(&self, initiator: bool) -> &MacKey {
        self.sending(!initiator)
    }
}

/// The hello keys of a link key (one per direction).
pub fn hello_key(link_key: &[u8; 32]) -> DirectedKeys {
    DirectedKeys::of(&hmac(link_key, &[HELLO_LABEL]))
}

/// One session's keys and public id.
#[derive(Clone, Debug)]
pub struct SessionKey {
    /// Public id, carried in every v2 header of the session (never 0).
    pub id: u64,
    /// The keys that tag the session's packets, one per direction.
    pub keys: DirectedKeys,
}

impl SessionKey {
    /// The session of a handshake between `initiator` and `responder` nonces on `robot_id`.
    pub fn derive(
        link_key: &[u8; 32],
        robot_id: u32,
        initiator: &[u8; 32],
        responder: &[u8; 32],
    ) -> Self {
        let k = hmac(
            link_key,
            &[SESSION_LABEL, &robot_id.to_le_bytes(), initiator, responder],
        );
        let idb = hmac(&k, &[ID_LABEL]);
        let mut id = [0u8; 8];
        id.copy_from_slice(&idb[..8]);
        // 0 marks "no session" on the wire (a hello); 2^-64 to need this.
        let id = u64::from_le_bytes(id).max(1);
        Self {
            id,
            keys: DirectedKeys::of(&k),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hmac_sha256_is_rfc_4231s() {
        // RFC 4231, test case 2: key "Jefe", data "what do ya want for nothing?".
        let t = hmac(b"Jefe", &[b"what do ya want ", b"for nothing?"]);
        let want = "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843";
        let got: String = t.iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(got, want);
    }

    #[test]
    fn tags_verify_only_for_their_key_and_message() {
        let k = MacKey::new(&[7; 32]);
        let other = MacKey::new(&[8; 32]);
        let t = k.tag(b"packet");
        assert!(k.verify(b"packet", &t));
        assert!(!k.verify(b"packeT", &t));
        assert!(!other.verify(b"packet", &t));
        let mut bad = t;
        bad[15] ^= 1;
        assert!(!k.verify(b"packet", &bad));
        assert!(!k.verify(b"packet", &t[..15]), "a short tag");
    }

    #[test]
    fn each_pair_of_nonces_gives_its_own_session() {
        let psk = [1u8; 32];
        let a = SessionKey::derive(&psk, 1, &[2; 32], &[3; 32]);
        let b = SessionKey::derive(&psk, 1, &[2; 32], &[4; 32]);
        let c = SessionKey::derive(&psk, 2, &[2; 32], &[3; 32]);
        let d = SessionKey::derive(&[9; 32], 1, &[2; 32], &[3; 32]);
        let ids = [a.id, b.id, c.id, d.id];
        for i in 0..4 {
            for j in i + 1..4 {
                assert_ne!(ids[i], ids[j]);
            }
        }
        let t = a.keys.i2r.tag(b"x");
        assert!(!b.keys.i2r.verify(b"x", &t) && !d.keys.i2r.verify(b"x", &t));
        // The two directions of one session never share a key.
        assert!(!a.keys.r2i.verify(b"x", &t));
        assert_eq!(SessionKey::derive(&psk, 1, &[2; 32], &[3; 32]).id, a.id);
    }
}
