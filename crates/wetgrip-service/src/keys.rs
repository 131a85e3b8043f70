//! API keys: made, listed and revoked by `wetgrip keys`; only a key's
//! SHA-256 is stored. Each key names the tenant it acts as.

use crate::store::{self, Db, KeyRow, StoreError};
use wetgrip_core::sha256_hex;

/// The keys' one error type.
#[derive(Debug, thiserror::Error)]
pub enum KeyError {
    /// The tenant name is not allowed.
    #[error("tenant: must be 1 to 64 of a-z, A-Z, 0-9, '-', '_', '.', got '{0}'")]
    Tenant(String),
    /// An imported key too short or with characters a header cannot carry.
    #[error("the key must be 32 to 256 visible ASCII characters (no spaces), got {0} characters")]
    Key(usize),
    /// An imported key that is already another tenant's.
    #[error("that key is already the key of another tenant")]
    Taken,
    /// An imported key that was revoked: it stays refused.
    #[error("that key was revoked on {0}; choose a new one")]
    Revoked(String),
    /// The store failed.
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// A new API key for `tenant`: `wg_` and 64 hex digits from two v4 UUIDs
/// (244 bits from the operating system's generator). Returns (id, key); the
/// key is shown once and only its hash is kept.
pub async fn create(db: &Db, tenant: &str) -> Result<(String, String), KeyError> {
    check_tenant(tenant)?;
    let key = format!(
        "wg_{}{}",
        uuid::Uuid::new_v4().simple(),
        uuid::Uuid::new_v4().simple()
    );
    let id = uuid::Uuid::new_v4().simple().to_string()[..12].to_string();
    store::insert_key(db, &id, tenant, &sha256_hex(key.as_bytes()), &key[..10]).await?;
    Ok((id, key))
}

fn check_tenant(tenant: &str) -> Result<(), KeyError> {
    let ok = !tenant.is_empty()
        && tenant.len() <= 64
        && tenant
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || matches!(b, b'-' | b'_' | b'.'));
    if ok {
        Ok(())
    } else {
        Err(KeyError::Tenant(tenant.chars().take(80).collect()))
    }
}

/// Stores a key the operator chose (a deployment's secret, e.g. in
/// docker-compose) for `tenant`, unless it is stored already: returns the
/// new key's id, or `None` when it was there (importing twice changes
/// nothing).
pub async fn import(db: &Db, tenant: &str, key: &str) -> Result<Option<String>, KeyError> {
    check_tenant(tenant)?;
    let len = key.chars().count();
    if !(32..=256).contains(&len) || !key.bytes().all(|b| b.is_ascii_graphic()) {
        return Err(KeyError::Key(len));
    }
    let hash = sha256_hex(key.as_bytes());
    match store::key_by_hash(db, &hash).await? {
        Some((_, Some(revoked))) => return Err(KeyError::Revoked(revoked)),
        Some((t, None)) if t == tenant => return Ok(None),
        Some(_) => return Err(KeyError::Taken),
        None => {}
    }
    let id = uuid::Uuid::new_v4().simple().to_string()[..12].to_string();
    store::insert_key(db, &id, tenant, &hash, &key[..10]).await?;
    Ok(Some(id))
}

/// Every key (never the key itself).
pub async fn list(db: &Db) -> Result<Vec<KeyRow>, KeyError> {
    Ok(store::list_keys(db).await?)
}

/// Revokes key `id`; false when there is no such active key.
pub async fn revoke(db: &Db, id: &str) -> Result<bool, KeyError> {
    Ok(store::revoke_key(db, id).await?)
}
