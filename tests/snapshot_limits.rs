//! Snapshots under the memory limit: the size counted first is the size built, and a restore's
//! allocation is bounded before parsing starts (a snapshot holding far more values than this
//! batch's own is refused unparsed).

use crash_env::env::{ActionMode, EnvConfig, EnvSpec, ResetOptions};
use crash_env::{preset, Batch, Error};

fn batch(n: usize) -> Batch {
    let spec = EnvSpec::new(
        &preset("default-2v2").unwrap(),
        EnvConfig::defaults(ActionMode::Damping),
    )
    .unwrap();
    let od = spec.obs_dim;
    let mut b = Batch::new(spec, n, 1, true).unwrap();
    b.reset(&[3], &ResetOptions::default(), None, &mut vec![0.0; n * od])
        .unwrap();
    b
}

#[test]
fn the_counted_size_is_the_built_size() {
    let b = batch(37);
    let s = b.snapshot().unwrap();
    assert_eq!(b.snapshot_len().unwrap(), s.len());
    let mut buf = vec![0u8; s.len()];
    b.snapshot_into(&mut buf).unwrap();
    assert_eq!(buf, s);
    assert!(b.snapshot_into(&mut vec![0u8; s.len() + 1]).is_err());
}

#[test]
fn a_snapshot_with_far_more_values_is_refused_unparsed() {
    let mut b = batch(4);
    let s = String::from_utf8(b.snapshot().unwrap()).unwrap();
    // The same document with one array blown up to a million values.
    let at = s.find("[").unwrap() + 1;
    let at = s[at..].find('[').unwrap() + at + 1;
    let big = format!("{}{}{}", &s[..at], "0,".repeat(1_000_000), &s[at..]);
    match b.restore(big.as_bytes()) {
        Err(Error::Invalid { message: Some(m), .. }) => assert!(m.contains("values"), "{m}"),
        other => panic!("{other:?}"),
    }
    b.restore(s.as_bytes()).unwrap();
}
