//! Where the bytes of a recording go: `cargo run --example rrd_sizes -- FILE.rrd` prints, per
//! entity, its chunks, rows and encoded (compressed) bytes, largest first.

#![allow(clippy::unwrap_used, clippy::print_stdout)] // a developer's tool

use std::collections::BTreeMap;
use std::io::BufReader;

fn main() {
    let path = std::env::args().nth(1).expect("usage: rrd_sizes FILE.rrd");
    let file = std::fs::File::open(&path).unwrap();
    let decoder =
        re_log_encoding::Decoder::<re_log_types::LogMsg>::decode_eager(BufReader::new(file))
            .unwrap();
    let mut encoder = re_log_encoding::Encoder::local().unwrap();
    // entity -> (chunks, rows, bytes)
    let mut sizes: BTreeMap<String, (u64, u64, u64)> = BTreeMap::new();
    for msg in decoder {
        let msg = msg.unwrap();
        let bytes = encoder.append(&msg).unwrap();
        let key = match &msg {
            re_log_types::LogMsg::ArrowMsg(store, arrow) => {
                let chunk = re_chunk::Chunk::from_arrow_msg(arrow).unwrap();
                let kind = if store.is_blueprint() {
                    "blueprint "
                } else {
                    ""
                };
                let rows = chunk.num_rows() as u64;
                let e = sizes
                    .entry(format!("{kind}{}", chunk.entity_path()))
                    .or_default();
                e.0 += 1;
                e.1 += rows;
                e.2 += bytes;
                continue;
            }
            other => format!("({:?})", std::mem::discriminant(other)),
        };
        let e = sizes.entry(key).or_default();
        e.0 += 1;
        e.2 += bytes;
    }
    let total: u64 = sizes.values().map(|s| s.2).sum();
    let mut rows: Vec<_> = sizes.into_iter().collect();
    rows.sort_by_key(|(_, s)| std::cmp::Reverse(s.2));
    println!("{:>12} {:>7} {:>9}  entity", "bytes", "chunks", "rows");
    for (name, (chunks, n, bytes)) in rows {
        println!("{bytes:>12} {chunks:>7} {n:>9}  {name}");
    }
    println!("{total:>12} total");
}
