//! The one source of randomness of a run. candle's CPU RNG cannot be seeded, so every draw
//! (initialisation, DRU noise, dropout masks, exploration, levers) comes from a `Rng` made here.

use rand::SeedableRng;

/// Portable, reproducible generator (ChaCha8: the same stream on every platform and version).
pub type Rng = rand_chacha::ChaCha8Rng;

/// The generator of run `seed`. `stream` separates independent consumers of one seed
/// (e.g. training episodes and probe episodes) so that adding one does not shift the other.
pub fn rng_for(seed: u64, stream: u64) -> Rng {
    let mut rng = Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}
