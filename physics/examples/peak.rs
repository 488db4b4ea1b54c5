//! The core's ceilings for the pair loop's roofline (BENCHMARKS.md, "Pair-loop speed"):
//! double-precision add + multiply throughput, scalar and in [`F4`] lanes (SSE2 and AVX2
//! builds of the same code, no FMA — the pair loops form none), and the memory bandwidth of
//! one core (a triad over arrays far larger than the caches).
//!
//! `cargo run --release -p csph-physics --example peak`

use csph_physics::lanes::F4;
use std::hint::black_box;
use std::time::Instant;

const CHAINS: usize = 12;

/// `CHAINS` independent chains of `x = x * a + b` (one multiply and one add per step and
/// lane), so that latency never limits: the throughput of the FP pipes.
#[inline(always)]
fn lanes_kernel(steps: usize, a: F4, b: F4) -> F4 {
    let mut x = [F4::splat(1.0); CHAINS];
    for _ in 0..steps {
        for v in x.iter_mut() {
            *v = *v * a + b;
        }
    }
    x.iter().fold(F4::splat(0.0), |s, v| s + *v)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn lanes_avx2(steps: usize, a: F4, b: F4) -> F4 {
    lanes_kernel(steps, a, b)
}

fn scalar_kernel(steps: usize, a: f64, b: f64) -> f64 {
    let mut x = [1.0f64; CHAINS];
    for _ in 0..steps {
        for v in x.iter_mut() {
            *v = *v * a + b;
        }
    }
    x.iter().sum()
}

fn best_of<T>(reps: usize, mut f: impl FnMut() -> T) -> f64 {
    (0..reps)
        .map(|_| {
            let t = Instant::now();
            black_box(f());
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

fn main() {
    let steps = 20_000_000;
    let (a, b) = (black_box(0.999_999_9), black_box(1e-9));
    let flops = |lanes: usize| (2 * CHAINS * steps * lanes) as f64;
    let t = best_of(5, || scalar_kernel(steps, a, b));
    println!("scalar f64 mul+add:        {:6.2} GFlop/s", flops(1) / t * 1e-9);
    let (a4, b4) = (F4::splat(a), F4::splat(b));
    let t = best_of(5, || lanes_kernel(steps / 4, a4, b4));
    println!("F4 lanes, baseline (SSE2): {:6.2} GFlop/s", flops(4) / 4.0 / t * 1e-9);
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked just above.
        let t = best_of(5, || unsafe { lanes_avx2(steps / 4, a4, b4) });
        println!("F4 lanes, AVX2:            {:6.2} GFlop/s", flops(4) / 4.0 / t * 1e-9);
    }
    // triad a = b + s c over 3 × 64 MiB: 24 bytes moved per element (two reads, one write)
    let n = 8 << 20;
    let (bv, cv) = (vec![1.0f64; n], vec![2.0f64; n]);
    let mut av = vec![0.0f64; n];
    let t = best_of(5, || {
        for ((x, y), z) in av.iter_mut().zip(&bv).zip(&cv) {
            *x = y + 0.5 * z;
        }
        av[n / 2]
    });
    println!("memory triad, one core:    {:6.2} GB/s", (24 * n) as f64 / t * 1e-9);
}
