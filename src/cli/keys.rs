//! `wetgrip keys`: API keys of a database (each a tenant). Works beside a
//! running server; a server that started open asks for keys as soon as one
//! exists.

use super::out;
use anyhow::Context as _;
use clap::{Args, Subcommand};
use std::fmt::Write as _;

/// The arguments.
#[derive(Args)]
pub struct KeysArgs {
    /// The database: a SQLite file or a PostgreSQL URL.
    #[arg(
        long,
        env = "WETGRIP_DATABASE",
        default_value = "./wetgrip.db",
        global = true
    )]
    pub database: String,
    #[command(subcommand)]
    command: KeysCommand,
}

#[derive(Subcommand)]
enum KeysCommand {
    /// Make a key for a tenant and print it (once: only its hash is kept).
    Create {
        /// The tenant the key acts as (1-64 of a-z, A-Z, 0-9, '-', '_', '.').
        #[arg(long)]
        tenant: String,
    },
    /// Store a key you chose, from WETGRIP_API_KEY (never from the command
    /// line, which other users can read), for a tenant; importing it again
    /// changes nothing (a deployment's provisioning step).
    Import {
        /// The tenant the key acts as.
        #[arg(long)]
        tenant: String,
        /// The key (32 to 256 visible ASCII characters).
        #[arg(
            long = "key-from-env",
            env = "WETGRIP_API_KEY",
            hide_env_values = true,
            hide = true
        )]
        key: Option<String>,
    },
    /// List the keys (id, tenant, prefix, created, revoked).
    List,
    /// Revoke a key by its id.
    Revoke {
        /// The key's id (from `list`).
        id: String,
    },
}

pub fn run(a: KeysArgs, o: &mut String) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Runtime::new().context("starting the async runtime")?;
    runtime.block_on(async {
        let db = wetgrip_service::store::open(&a.database)
            .await
            .with_context(|| {
                format!(
                    "database {}",
                    wetgrip_service::store::Location::parse(&a.database).redacted()
                )
            })?;
        match a.command {
            KeysCommand::Create { tenant } => {
                let (id, key) = wetgrip_service::keys::create(&db, &tenant).await?;
                out!(o, "{key}");
                eprintln!("key {id} for tenant '{tenant}': send it as `Authorization: Bearer <key>`; it is not shown again");
            }
            KeysCommand::Import { tenant, key } => {
                let Some(key) = key.filter(|k| !k.is_empty()) else {
                    anyhow::bail!("set WETGRIP_API_KEY to the key to import (it is read only from the environment)");
                };
                match wetgrip_service::keys::import(&db, &tenant, &key).await? {
                    Some(id) => out!(o, "imported key {id} for tenant '{tenant}'"),
                    None => out!(o, "the key of tenant '{tenant}' is stored already"),
                }
            }
            KeysCommand::List => {
                out!(o, "id\ttenant\tprefix\tcreated\trevoked");
                for k in wetgrip_service::keys::list(&db).await? {
                    out!(
                        o,
                        "{}\t{}\t{}...\t{}\t{}",
                        k.id,
                        k.tenant,
                        k.prefix,
                        k.created,
                        k.revoked.as_deref().unwrap_or("-")
                    );
                }
            }
            KeysCommand::Revoke { id } => {
                if !wetgrip_service::keys::revoke(&db, &id).await? {
                    anyhow::bail!("no active key with id '{id}'");
                }
                out!(o, "revoked {id}");
            }
        }
        db.close().await;
        Ok(())
    })
}
