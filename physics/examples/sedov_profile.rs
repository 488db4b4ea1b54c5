//! Prints the exact Sedov–Taylor profile (r, ρ, u, p) on 4001 radii up to 1.2 R(t), for checking a run by radius: `cargo run --release -p csph-physics --example sedov_profile -- GAMMA DIM ENERGY RHO0 T`.
use csph_physics::exact::sedov::Sedov;
fn main() {
    let a: Vec<f64> = std::env::args().skip(1).filter_map(|s| s.parse().ok()).collect();
    if a.len() != 5 {
        eprintln!("usage: sedov_profile GAMMA DIM ENERGY RHO0 T");
        std::process::exit(2);
    }
    let s = match Sedov::new(a[0], a[1] as usize, a[2], a[3]) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("sedov_profile: {e}");
            std::process::exit(2);
        }
    };
    let t = a[4];
    let r_s = s.shock_radius(t);
    println!("r,rho,v,p");
    for k in 0..=4000 {
        let r = r_s * 1.2 * k as f64 / 4000.0;
        let q = s.state(r, t);
        let (rho, v, p) = (q.rho, q.u, q.p);
        println!("{r},{rho},{v},{p}");
    }
}
