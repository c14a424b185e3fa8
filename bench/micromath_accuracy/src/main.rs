//! The largest error of micromath 2.1's f32 functions against libm's over the inputs the
//! firmware's f32 code gives them: the LayerNorm's square root of a row variance plus ε, the
//! tokens' sine and cosine of elevation and azimuth, the head's exponential of a log-σ.

use micromath::F32Ext;

fn main() {
    let n = 1_000_000;
    let (mut sqrt, mut invsqrt, mut sin, mut cos, mut exp) = (0f32, 0f32, 0f32, 0f32, 0f32);
    for i in 0..n {
        let t = i as f32 / n as f32;
        let variance = 1e-5 + 100.0 * t * t;
        sqrt = sqrt.max((F32Ext::sqrt(variance) / libm::sqrtf(variance) - 1.0).abs());
        invsqrt = invsqrt.max((F32Ext::invsqrt(variance) * libm::sqrtf(variance) - 1.0).abs());
        let angle = -3.2 + 6.4 * t;
        sin = sin.max((F32Ext::sin(angle) - libm::sinf(angle)).abs());
        cos = cos.max((F32Ext::cos(angle) - libm::cosf(angle)).abs());
        let log_sigma = -8.0 + 14.0 * t;
        exp = exp.max((F32Ext::exp(log_sigma) / libm::expf(log_sigma) - 1.0).abs());
    }
    println!("| function | inputs | largest error against libm |");
    println!("|---|---|---:|");
    println!("| sqrt | variance 1e-5 .. 100 | {sqrt:.2e} (relative) |");
    println!("| invsqrt | variance 1e-5 .. 100 | {invsqrt:.2e} (relative) |");
    println!("| sin | −3.2 .. 3.2 rad | {sin:.2e} (absolute) |");
    println!("| cos | −3.2 .. 3.2 rad | {cos:.2e} (absolute) |");
    println!("| exp | log-σ −8 .. 6 | {exp:.2e} (relative) |");
}
