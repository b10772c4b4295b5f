use std::num::NonZero;
use std::time::Instant;
use kiddo::{ImmutableKdTree, SquaredEuclidean};
fn main() {
    let pair = psi_perceive::bench::cloud_pair(5000, 1);
    let pts = &pair.source;
    let tree = ImmutableKdTree::<f32, 3>::new_from_slice(pts).unwrap();
    let k = NonZero::new(20).unwrap();
    let mut kth: Vec<f32> = pts.iter().map(|p| tree.query(p).nearest_n::<SquaredEuclidean<f32>>(k).execute().last().unwrap().distance).collect();
    kth.sort_by(f32::total_cmp);
    println!("kth dist mm: p10 {:.2} p50 {:.2} p90 {:.2}", kth[kth.len()/10].sqrt()*1e3, kth[kth.len()/2].sqrt()*1e3, kth[kth.len()*9/10].sqrt()*1e3);
    for f in [1.0f32, 1.5, 2.0] {
        let r2 = kth[kth.len()/2] * f;
        let t = Instant::now();
        let (mut tot, mut short) = (0, 0);
        for p in pts { let n = tree.query(p).within::<SquaredEuclidean<f32>>(r2).unsorted().execute().len(); tot += n; if n < 20 { short += 1; } }
        println!("factor {f}: {:.3} us/q, mean found {:.1}, short {short}", t.elapsed().as_secs_f64()*1e6/pts.len() as f64, tot as f64 / pts.len() as f64);
    }
}
