//! API keys: made, listed and revoked by `wetgrip keys`; only a key's
//! SHA-256 is stored. Each key names the tenant it acts as.

use crate::store::Db;
use crate::store::{self, KeyRow, StoreError};
use wetgrip_core::sha256_hex;

/// The keys' one error type.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// The tenant name is not allowed.
    #[error("tenant: must be 1 to 64 of a-z, A-Z, 0-9, '-', '_', '.', got '{0}'")]
    Tenant(String),
    /// The store failed.
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// A new API key for `tenant`: `wg_` and 64 hex digits from two v4 UUIDs
/// (244 bits from the operating system's generator). Returns (id, key); the
/// key is shown once and only its hash is kept.
pub async fn create(db: &Db, tenant: &str) -> Result<(String, String), KeyError> {
    let ok = !tenant.is_empty()
        && tenant.len() <= 64
        && tenant
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.'));
    if !ok {
        return Err(KeyError::Tenant(tenant.chars().take(80).collect()));
    }
    let key = format!(
        "wg_{}{}",
        uuid::Uuid::new_v4().simple(),
        uuid::Uuid::new_v4().simple()
    );
    let id = uuid::Uuid::new_v4().simple().to_string()[..12].to_string();
    store::insert_key(db, &id, tenant, &sha256_hex(key.as_bytes()), &key[..10]).await?;
    Ok((id, key))
}

/// Every key (never the key itself).
pub async fn list(db: &Db) -> Result<Vec<KeyRow>, KeyError> {
    Ok(store::list_keys(db).await?)
}

/// Revokes key `id`; false when there is no such active key.
pub async fn revoke(db: &Db, id: &str) -> Result<bool, KeyError> {
    Ok(store::revoke_key(db, id).await?)
}
