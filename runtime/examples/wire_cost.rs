//! What the wire format costs: encodes and decodes a 2D halo-state message of N particles
//! exactly as the MPI transport does (and as the emulator charges it), and prints the median
//! thread CPU time of each over repetitions, per message and per f64 carried.
//!
//!     cargo run --release -p csph-runtime --example wire_cost [N ...]

use csph_physics::Vector;
use csph_runtime::message::{HaloState, Message};
use csph_runtime::transport::serialise_round_trip;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn main() {
    let sizes: Vec<usize> = std::env::args().skip(1).filter_map(|a| a.parse().ok()).collect();
    let sizes = if sizes.is_empty() {
        vec![100, 1000, 10000]
    } else {
        sizes
    };
    println!("particles,bytes,f64_values,encode_us,decode_us,encode_ns_per_f64,decode_ns_per_f64");
    for n in sizes {
        let mut st = HaloState::<2>::default();
        for i in 0..n {
            let f = i as f64;
            st.x.push(Vector::<2>::new(f * 1e-6, 2.0 * f * 1e-6));
            st.v.push(Vector::<2>::new(1.0 + f, -f));
            st.rho.push(7287.0 + f);
            st.p.push(1e9 + f);
            st.c.push(2600.0 + f);
            st.e.push(1e5 + f);
            st.h.push(1e-6);
        }
        let values = 9 * n;
        let (mut enc, mut dec) = (Vec::new(), Vec::new());
        let mut bytes = 0;
        for _ in 0..31 {
            let msg = Message::HaloState {
                step: 1,
                offset: Vector::<2>::zeros(),
                state: st.clone(),
            };
            match serialise_round_trip(0, 1, msg) {
                Ok(s) => {
                    enc.push(s.encode_s);
                    dec.push(s.decode_s);
                    bytes = s.bytes;
                }
                Err(e) => {
                    eprintln!("wire_cost: {e}");
                    std::process::exit(1);
                }
            }
        }
        let (e, d) = (median(enc), median(dec));
        println!(
            "{n},{bytes},{values},{:.1},{:.1},{:.2},{:.2}",
            e * 1e6,
            d * 1e6,
            e * 1e9 / values as f64,
            d * 1e9 / values as f64
        );
    }
}
