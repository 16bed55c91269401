//! States cut to what a host's agents can reach, for a run spanning machines: with a
//! communication range, an agent computes terms only with partners within it, so a host needs
//! only the positions within range of one of its agents. The plant's side sends each host its
//! own state (`state/<host>`); a position left out arrives as +∞, which the agents' range test
//! rejects exactly as it rejects the true position (that position was beyond the range of
//! every agent of the host), so the controls stay bit for bit the same. Without a range every
//! position goes.

use core::ops::Range;
use hmas_model::Vec3;
use hmas_runtime::msg::StateHeader;

/// A state cut for the agents `agents`: the header, N as a `u64`, a byte per agent (1: its
/// position follows), zeros to a multiple of 8, then the positions kept, in order. Written
/// into `out`.
pub(crate) fn cut(
    header: &StateHeader,
    x: &[Vec3],
    agents: &Range<usize>,
    range_sq: Option<f64>,
    out: &mut Vec<u8>,
) {
    out.clear();
    out.extend_from_slice(bytemuck::bytes_of(header));
    out.extend_from_slice(&(x.len() as u64).to_le_bytes());
    let mask = out.len();
    out.extend((0..x.len()).map(|j| u8::from(reaches(x, j, agents, range_sq))));
    out.resize(mask + x.len().next_multiple_of(8), 0);
    for (j, p) in x.iter().enumerate() {
        if out[mask + j] == 1 {
            out.extend_from_slice(bytemuck::bytes_of(p));
        }
    }
}

/// Whether agent j's position can matter to one of `agents`: it is one of them, or within the
/// range of one, by the very test the pair terms make (`hmas_model::sim`).
fn reaches(x: &[Vec3], j: usize, agents: &Range<usize>, range_sq: Option<f64>) -> bool {
    let Some(r2) = range_sq else {
        return true;
    };
    let mine = agents.start.min(x.len())..agents.end.min(x.len());
    mine.contains(&j) || x[mine].iter().any(|xi| !rejects(&x[j], xi, r2))
}

/// The pair terms' range test: the link from agent i (at `xi`) to j (at `xj`) is broken.
/// Written as they write it, so that NaN is kept, as they keep it.
fn rejects(xj: &Vec3, xi: &Vec3, r2: f64) -> bool {
    (xj - xi).norm_squared() > r2
}

/// A cut state read back: its header, and its positions into `x` (+∞ where left out); `None`
/// when `b` does not hold one.
pub(crate) fn uncut<'a>(b: &'a [u8], x: &mut Vec<Vec3>) -> Option<&'a StateHeader> {
    let split = size_of::<StateHeader>();
    let header = bytemuck::try_from_bytes(b.get(..split)?).ok()?;
    let n = u64::from_le_bytes(b.get(split..split + 8)?.try_into().ok()?);
    let n = usize::try_from(n).ok().filter(|&n| n <= b.len())?;
    let split = split + 8;
    let mask = b.get(split..split + n)?;
    let positions = b.get(split + n.next_multiple_of(8)..)?;
    let kept: &[Vec3] = bytemuck::try_cast_slice(positions).ok()?;
    if kept.len() != mask.iter().filter(|&&m| m == 1).count() {
        return None;
    }
    let mut kept = kept.iter();
    x.clear();
    x.extend(mask.iter().map(|&m| match m {
        1 => *kept.next().unwrap_or(&Vec3::repeat(f64::INFINITY)),
        _ => Vec3::repeat(f64::INFINITY),
    }));
    Some(header)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_cut_state_keeps_what_is_within_range_and_reads_back() {
        let x = [
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(5.0, 0.0, 0.0),
            Vec3::new(0.5, 0.5, 0.0),
        ];
        let h = StateHeader {
            tick: 7,
            ..Default::default()
        };
        let mut b = Vec::new();
        let mut back = Vec::new();
        cut(&h, &x, &(0..1), Some(1.0), &mut b);
        let got = uncut(&b, &mut back).unwrap();
        assert_eq!(got.tick, 7);
        assert_eq!(
            &back[..2],
            &x[..2],
            "agent 0 and one at the range's very edge"
        );
        assert!(back[2].x.is_infinite(), "beyond the range");
        assert_eq!(back[3], x[3]);
        cut(&h, &x, &(0..1), None, &mut b);
        uncut(&b, &mut back).unwrap();
        assert_eq!(back, x, "no range: every position");
        assert!(uncut(&b[..b.len() - 1], &mut back).is_none());
        assert!(uncut(&b[..100], &mut back).is_none());
    }
}
