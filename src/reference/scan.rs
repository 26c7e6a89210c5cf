//! Exclusive prefix sum: the CPU twin of the GPU scan used for binning and split offsets.

/// Exclusive prefix sum of `input`: `out[i] = input[0] + ... + input[i - 1]`; returns the total too.
///
/// Wrapping `u32` arithmetic, exactly like the GPU scan.
pub fn exclusive_scan(input: &[u32]) -> (Vec<u32>, u32) {
    let mut out = Vec::with_capacity(input.len());
    let mut acc = 0u32;
    for &v in input {
        out.push(acc);
        acc = acc.wrapping_add(v);
    }
    (out, acc)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scan_of_odd_length() {
        let input: Vec<u32> = (0..15_071u32).map(|i| (i * 7919) % 13).collect();
        let (out, total) = exclusive_scan(&input);
        assert_eq!(out.len(), input.len());
        assert_eq!(out[0], 0);
        for i in 1..input.len() {
            assert_eq!(out[i], out[i - 1] + input[i - 1]);
        }
        assert_eq!(total, input.iter().sum::<u32>());
        assert_eq!(exclusive_scan(&[]), (vec![], 0));
    }
}
