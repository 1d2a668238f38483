//! A run's iceoryx2 configuration as a file, for iceoryx2's own tools.
//!
//! Every run's files carry a private prefix ([`ServiceNames::file_prefix`]), so `iox2`
//! with its default configuration sees none of them. iceoryx2 (and so `iox2`) first looks
//! for `config/iceoryx2.toml` under the working folder: the launcher writes the run's
//! configuration there, in the run folder, and `cd <run> && iox2 service list` lists the
//! run's topics.

use super::{IpcError, ServiceNames, Svc};
use iceoryx2::prelude::{CallbackProgression, Config, FilePath, SemanticString};
use iceoryx2::service::Service as _;
use std::path::{Path, PathBuf};

/// The config file iceoryx2 looks for first, relative to the working folder.
pub const TOOL_CONFIG_FILE: &str = "config/iceoryx2.toml";

/// Writes `names`' configuration to `dir/config/iceoryx2.toml`; returns its path.
pub fn write_tool_config(names: &ServiceNames, dir: &Path) -> Result<PathBuf, IpcError> {
    let config = names.iceoryx_config()?;
    let text = toml::to_string(&config).map_err(|e| IpcError::ToolConfig {
        path: dir.join(TOOL_CONFIG_FILE),
        reason: e.to_string(),
    })?;
    let path = dir.join(TOOL_CONFIG_FILE);
    let io = |e: std::io::Error| IpcError::ToolConfig {
        path: path.clone(),
        reason: e.to_string(),
    };
    std::fs::create_dir_all(path.parent().expect("config/ has a parent")).map_err(io)?;
    let header = format!(
        "# iceoryx2's configuration of the run with service prefix `{}`: run iceoryx2's tools\n# from the run folder (`iox2 service list`) to see its topics.\n",
        names.prefix()
    );
    std::fs::write(&path, header + &text).map_err(io)?;
    Ok(path)
}

/// The services (full names) that the configuration file at `path` shows: what `iox2
/// service list` lists with it.
pub fn services_seen_through(path: &Path) -> Result<Vec<String>, IpcError> {
    let fail = |reason: String| IpcError::ToolConfig {
        path: path.to_owned(),
        reason,
    };
    let file = FilePath::new(path.as_os_str().as_encoded_bytes())
        .map_err(|e| fail(format!("not a usable path: {e:?}")))?;
    let config = Config::from_file(&file).map_err(|e| fail(format!("{e:?}")))?;
    let mut names = Vec::new();
    Svc::list(&config, |details| {
        names.push(details.static_details.name().to_string());
        CallbackProgression::Continue
    })
    .map_err(|e| fail(format!("listing the services: {e:?}")))?;
    names.sort();
    Ok(names)
}
