//! Fuzz target: the streaming decoder on arbitrary bytes in arbitrary chunks. It must never
//! panic, count every error, and re-encode every frame it accepts to bytes that decode to the
//! same frame.

use slimdog_protocol::wire::{Decoder, MAX_WIRE_LEN, encode};

fn main() {
    afl::fuzz!(|data: &[u8]| {
        // The first byte picks the chunk size, the rest is the stream.
        let Some((&chunk, stream)) = data.split_first() else {
            return;
        };
        let chunk = usize::from(chunk % 64) + 1;
        let mut decoder = Decoder::new();
        let mut errors = 0u64;
        let mut frames = 0u64;
        for part in stream.chunks(chunk) {
            for result in decoder.feed(part) {
                match result {
                    Ok(frame) => {
                        frames += 1;
                        let mut buf = [0u8; MAX_WIRE_LEN];
                        let n = encode(&frame, &mut buf).expect("an accepted frame re-encodes");
                        let mut again = Decoder::new();
                        let back: Vec<_> = again.feed(&buf[..n]).collect();
                        assert_eq!(back, vec![Ok(frame)]);
                    }
                    Err(_) => errors += 1,
                }
            }
        }
        let stats = decoder.stats();
        assert_eq!(stats.errors(), errors);
        assert_eq!(stats.frames, frames);
        assert_eq!(stats.bytes, stream.len() as u64);
    });
}
