//! What each entity of a recording costs in its file: the recording is read back with Rerun's
//! decoder and every message encoded again, one at a time, as the file sink wrote it (each
//! chunk compressed on its own), so the bytes of each are what it took in the file.

use std::collections::BTreeMap;
use std::path::Path;

use crate::error::BridgeError;

/// Bytes per entity (the blueprint's messages as `(blueprint)`, the store's info as
/// `(store info)`), largest first.
pub fn entity_sizes(path: &Path) -> Result<Vec<(String, u64)>, BridgeError> {
    let err =
        |e: &dyn std::fmt::Display| BridgeError::Rerun(format!("reading {}: {e}", path.display()));
    let file = std::fs::File::open(path).map_err(|e| err(&e))?;
    let decoder = re_log_encoding::Decoder::<re_log_types::LogMsg>::decode_eager(
        std::io::BufReader::new(file),
    )
    .map_err(|e| err(&e))?;
    let mut encoder = re_log_encoding::Encoder::new_eager(
        re_build_info::CrateVersion::LOCAL,
        re_log_encoding::EncodingOptions::PROTOBUF_COMPRESSED,
        std::io::sink(),
    )
    .map_err(|e| err(&e))?;
    let mut sizes: BTreeMap<String, u64> = BTreeMap::new();
    for msg in decoder {
        let msg = msg.map_err(|e| err(&e))?;
        let bytes = encoder.append(&msg).map_err(|e| err(&e))?;
        let key = match &msg {
            re_log_types::LogMsg::ArrowMsg(store, _) if store.is_blueprint() => {
                "(blueprint)".to_string()
            }
            re_log_types::LogMsg::ArrowMsg(_, arrow) => re_chunk::Chunk::from_arrow_msg(arrow)
                .map_err(|e| err(&e))?
                .entity_path()
                .to_string(),
            _ => "(store info)".to_string(),
        };
        *sizes.entry(key).or_default() += bytes;
    }
    let mut v: Vec<(String, u64)> = sizes.into_iter().collect();
    v.sort_by(|a, b| b.1.cmp(&a.1).then_with(|| a.0.cmp(&b.0)));
    Ok(v)
}
