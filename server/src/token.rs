//! Secret tokens and their SHA-256, which is all the store keeps of them.
//!
//! A token is 32 random bytes in hex behind a role prefix (`adm_…`, `lab_…`); [`crate::auth`]
//! reads them from requests and decides the role.

use std::fmt;

use sha2::{Digest, Sha256};
use subtle::ConstantTimeEq;

/// A secret token. Its `Debug` does not show it.
#[derive(Clone, PartialEq, Eq)]
pub struct Token(String);

impl Token {
    /// A fresh random token behind `prefix` (`adm` or `lab`).
    pub fn generate(prefix: &str) -> anyhow::Result<Token> {
        let mut bytes = [0u8; 32];
        getrandom::fill(&mut bytes)
            .map_err(|err| anyhow::anyhow!("the OS random source failed: {err}"))?;
        let mut token = format!("{prefix}_");
        for b in bytes {
            token.push_str(&format!("{b:02x}"));
        }
        Ok(Token(token))
    }

    pub fn expose(&self) -> &str {
        &self.0
    }

    pub fn hash(&self) -> TokenHash {
        TokenHash::of(&self.0)
    }
}

impl fmt::Debug for Token {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("Token(…)")
    }
}

/// SHA-256 of a token: what the store keeps.
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
pub struct TokenHash([u8; 32]);

impl TokenHash {
    pub fn of(token: &str) -> TokenHash {
        TokenHash(Sha256::digest(token.as_bytes()).into())
    }

    pub fn from_slice(bytes: &[u8]) -> Option<TokenHash> {
        <[u8; 32]>::try_from(bytes).ok().map(TokenHash)
    }

    pub fn as_bytes(&self) -> &[u8] {
        &self.0
    }

    /// Constant-time equality.
    pub fn matches(&self, other: &TokenHash) -> bool {
        self.0.ct_eq(&other.0).into()
    }
}

impl fmt::Debug for TokenHash {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("TokenHash(…)")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tokens_are_random_prefixed_and_hidden_from_debug() {
        let a = Token::generate("lab").expect("random");
        let b = Token::generate("lab").expect("random");
        assert_ne!(a, b);
        assert!(a.expose().starts_with("lab_"));
        assert_eq!(a.expose().len(), 4 + 64);
        assert_eq!(format!("{a:?}"), "Token(…)");
    }

    #[test]
    fn hashes_match_only_their_token() {
        let token = Token::generate("adm").expect("random");
        assert!(token.hash().matches(&TokenHash::of(token.expose())));
        assert!(!token.hash().matches(&TokenHash::of("something else")));
    }
}
