//! Colour spaces and colour differences used by the hierarchy's appearance attributes:
//! HSV (the 5-bin histograms of 2D texlets, §4.1.1), CIE L*a*b* and the CIE 1994 colour
//! difference ΔE*94 (co-colority, §4.1.3).
//!
//! Colours are sRGB triples in `0..=255` as `f64` (means of pixels are not integers).
//! L*a*b* uses the D65 white point and the sRGB transfer function (IEC 61966-2-1);
//! ΔE*94 uses the graphic-arts weights `kL = 1, K1 = 0.045, K2 = 0.015` (CIE 116-1995).
//! Written by hand: a few standard formulas.

/// sRGB (0-255) to HSV: hue in degrees `[0, 360)`, saturation and value in `[0, 1]`.
/// Grey has hue 0 and saturation 0.
pub fn rgb_to_hsv(rgb: [f64; 3]) -> [f64; 3] {
    let [r, g, b] = rgb.map(|c| (c / 255.0).clamp(0.0, 1.0));
    let max = r.max(g).max(b);
    let min = r.min(g).min(b);
    let d = max - min;
    let h = if d <= 0.0 {
        0.0
    } else if max == r {
        60.0 * ((g - b) / d).rem_euclid(6.0)
    } else if max == g {
        60.0 * ((b - r) / d + 2.0)
    } else {
        60.0 * ((r - g) / d + 4.0)
    };
    let s = if max <= 0.0 { 0.0 } else { d / max };
    [h.rem_euclid(360.0), s, max]
}

fn srgb_to_linear(c: f64) -> f64 {
    let c = (c / 255.0).clamp(0.0, 1.0);
    if c <= 0.04045 {
        c / 12.92
    } else {
        ((c + 0.055) / 1.055).powf(2.4)
    }
}

/// sRGB (0-255) to CIE L*a*b* (D65): `L*` in `[0, 100]`.
pub fn rgb_to_lab(rgb: [f64; 3]) -> [f64; 3] {
    let [r, g, b] = rgb.map(srgb_to_linear);
    // sRGB -> XYZ (D65), IEC 61966-2-1.
    let x = 0.4124 * r + 0.3576 * g + 0.1805 * b;
    let y = 0.2126 * r + 0.7152 * g + 0.0722 * b;
    let z = 0.0193 * r + 0.1192 * g + 0.9505 * b;
    let (xn, yn, zn) = (0.95047, 1.0, 1.08883);
    let f = |t: f64| {
        let d: f64 = 6.0 / 29.0;
        if t > d * d * d {
            t.cbrt()
        } else {
            t / (3.0 * d * d) + 4.0 / 29.0
        }
    };
    let (fx, fy, fz) = (f(x / xn), f(y / yn), f(z / zn));
    [116.0 * fy - 16.0, 500.0 * (fx - fy), 200.0 * (fy - fz)]
}

/// The CIE 1994 colour difference ΔE*94 between two L*a*b* colours (graphic-arts weights,
/// the first colour is the reference: `S_C = 1 + 0.045 C*_1`, `S_H = 1 + 0.015 C*_1`).
pub fn delta_e94_lab(lab1: [f64; 3], lab2: [f64; 3]) -> f64 {
    let dl = lab1[0] - lab2[0];
    let c1 = lab1[1].hypot(lab1[2]);
    let c2 = lab2[1].hypot(lab2[2]);
    let dc = c1 - c2;
    let da = lab1[1] - lab2[1];
    let db = lab1[2] - lab2[2];
    let dh_sq = (da * da + db * db - dc * dc).max(0.0);
    let sc = 1.0 + 0.045 * c1;
    let sh = 1.0 + 0.015 * c1;
    ((dl * dl) + (dc / sc).powi(2) + dh_sq / (sh * sh)).sqrt()
}

/// ΔE*94 between two sRGB colours (0-255), made symmetric by using the larger of the two
/// orders (ΔE*94 weights chroma by the reference colour, so it is not symmetric; a relation
/// between two texlets has no reference).
pub fn delta_e94(rgb1: [f64; 3], rgb2: [f64; 3]) -> f64 {
    let (a, b) = (rgb_to_lab(rgb1), rgb_to_lab(rgb2));
    delta_e94_lab(a, b).max(delta_e94_lab(b, a))
}

/// Euclidean RGB distance normalised to `[0, 1]` (divided by `255 sqrt(3)`, the distance
/// from black to white).
pub fn rgb_distance(rgb1: [f64; 3], rgb2: [f64; 3]) -> f64 {
    let d = (0..3)
        .map(|k| (rgb1[k] - rgb2[k]).powi(2))
        .sum::<f64>()
        .sqrt();
    d / (255.0 * 3f64.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hsv_of_primaries_and_grey() {
        assert_eq!(rgb_to_hsv([255.0, 0.0, 0.0]), [0.0, 1.0, 1.0]);
        assert_eq!(rgb_to_hsv([0.0, 255.0, 0.0]), [120.0, 1.0, 1.0]);
        assert_eq!(rgb_to_hsv([0.0, 0.0, 255.0]), [240.0, 1.0, 1.0]);
        let g = rgb_to_hsv([128.0, 128.0, 128.0]);
        assert_eq!((g[0], g[1]), (0.0, 0.0));
        assert!((g[2] - 128.0 / 255.0).abs() < 1e-12);
        // Magenta wraps to 300 degrees.
        assert!((rgb_to_hsv([255.0, 0.0, 255.0])[0] - 300.0).abs() < 1e-9);
    }

    #[test]
    fn lab_of_white_and_red_match_the_published_values() {
        // White is L* = 100, a* = b* = 0; sRGB red is (53.24, 80.09, 67.20) (Lindbloom's
        // calculator, D65) to about 0.05 with the 4-digit matrix.
        let w = rgb_to_lab([255.0; 3]);
        assert!(
            (w[0] - 100.0).abs() < 0.01 && w[1].abs() < 0.05 && w[2].abs() < 0.05,
            "{w:?}"
        );
        let r = rgb_to_lab([255.0, 0.0, 0.0]);
        assert!((r[0] - 53.24).abs() < 0.05, "{r:?}");
        assert!((r[1] - 80.09).abs() < 0.1, "{r:?}");
        assert!((r[2] - 67.20).abs() < 0.1, "{r:?}");
    }

    #[test]
    fn delta_e94_hand_computed_pair() {
        // Lab1 = (50, 20, 0), Lab2 = (40, 0, 10): dL = 10, C1 = 20, C2 = 10, dC = 10,
        // da = 20, db = -10, dH^2 = 400 + 100 - 100 = 400; S_C = 1.9, S_H = 1.3;
        // dE94 = sqrt(100 + (10/1.9)^2 + 400/1.69) = sqrt(100 + 27.7008 + 236.6864) = 19.0890.
        let d = delta_e94_lab([50.0, 20.0, 0.0], [40.0, 0.0, 10.0]);
        assert!((d - 19.0890).abs() < 1e-3, "{d}");
        // Lightness differences count fully, identical colours give 0.
        assert!((delta_e94_lab([50.0, 0.0, 0.0], [45.0, 0.0, 0.0]) - 5.0).abs() < 1e-12);
        assert_eq!(delta_e94([10.0, 20.0, 30.0], [10.0, 20.0, 30.0]), 0.0);
    }

    #[test]
    fn rgb_distance_is_normalised() {
        assert!((rgb_distance([0.0; 3], [255.0; 3]) - 1.0).abs() < 1e-12);
        assert!((rgb_distance([0.0; 3], [255.0, 0.0, 0.0]) - 1.0 / 3f64.sqrt()).abs() < 1e-12);
    }
}
