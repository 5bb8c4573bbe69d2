//! Agreement of the ground class (2) between two versions of one cloud (same points, same
//! order): `ground_agreement REFERENCE.laz TEST.laz` prints agreement, and both error kinds.

fn main() {
    let a: Vec<String> = std::env::args().collect();
    if a.len() != 3 {
        eprintln!("usage: ground_agreement REFERENCE TEST");
        std::process::exit(2);
    }
    let r = cambium::io::read_path(a[1].as_ref()).unwrap_or_else(|e| panic!("{e}"));
    let t = cambium::io::read_path(a[2].as_ref()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(r.len(), t.len(), "the clouds differ in size");
    let (rc, tc) = (r.classification.unwrap(), t.classification.unwrap());
    let (mut agree, mut missed, mut false_ground) = (0usize, 0usize, 0usize);
    for i in 0..rc.len() {
        match (rc[i] == 2, tc[i] == 2) {
            (a, b) if a == b => agree += 1,
            (true, false) => missed += 1,
            _ => false_ground += 1,
        }
    }
    let mut by_class = std::collections::BTreeMap::new();
    for i in 0..rc.len() {
        if rc[i] != 2 && tc[i] == 2 {
            *by_class.entry(rc[i]).or_insert(0usize) += 1;
        }
    }
    println!("false_ground_by_reference_class={by_class:?}");
    let n = rc.len() as f64;
    println!("points={}", rc.len());
    println!("agreement={:.4}", agree as f64 / n);
    println!("ground_missed={:.4}", missed as f64 / n);
    println!("false_ground={:.4}", false_ground as f64 / n);
}
