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
    /// SQLite database file.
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
            .with_context(|| format!("database {}", a.database))?;
        match a.command {
            KeysCommand::Create { tenant } => {
                let (id, key) = wetgrip_service::keys::create(&db, &tenant).await?;
                out!(o, "{key}");
                eprintln!("key {id} for tenant '{tenant}': send it as `Authorization: Bearer <key>`; it is not shown again");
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
