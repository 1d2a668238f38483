//! The fingerprint of a run's estimates: FNV-1a over the bits of every state vector in
//! order, chained. The offline run and the pipeline must give the same one bit for bit
//! (the default scenario's is `94f966a74ace60ce`); the recorder computes it from what it
//! received, the launcher's report from the offline run.

/// Where every chain starts (FNV-1a's offset basis).
pub const FINGERPRINT_SEED: u64 = 0xcbf2_9ce4_8422_2325;

/// `previous` chained with the bits of `state`.
pub fn chain_fingerprint(previous: u64, state: &[f64]) -> u64 {
    state
        .iter()
        .flat_map(|v| v.to_bits().to_le_bytes())
        .fold(previous, |h, b| {
            (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_bit_counts_and_order_matters() {
        let a = chain_fingerprint(FINGERPRINT_SEED, &[1.0, 2.0]);
        assert_ne!(a, chain_fingerprint(FINGERPRINT_SEED, &[2.0, 1.0]));
        assert_ne!(
            a,
            chain_fingerprint(
                FINGERPRINT_SEED,
                &[1.0, f64::from_bits(2.0f64.to_bits() ^ 1)]
            )
        );
        assert_eq!(
            a,
            chain_fingerprint(chain_fingerprint(FINGERPRINT_SEED, &[1.0]), &[2.0])
        );
    }
}
