//! PNG pictures of the lattice: every node a disc at its true hexagonal position, shaded by
//! its particle count (as the paper's Fig. 5); solid geometry grey, sinks pale blue.

use crate::error::GmlgError;
use crate::world::{SINK, SOLID, World};
use std::path::Path;

/// An RGB raster.
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

/// Colour of a node with `n` particles (0..=7), or of geometry.
pub fn node_colour(n: u32, geom: u8) -> [u8; 3] {
    if geom & SOLID != 0 {
        return [120, 120, 120];
    }
    if geom & SINK != 0 {
        return [200, 225, 255];
    }
    if n == 0 {
        return [250, 250, 250];
    }
    let t = (n.min(7) as f64) / 7.0;
    let lerp = |a: f64, b: f64| (a + (b - a) * t).round() as u8;
    [lerp(235.0, 90.0), lerp(200.0, 50.0), lerp(140.0, 10.0)]
}

/// Render the world; `scale` is pixels per lattice unit (node spacing).
pub fn render(w: &World, scale: u32) -> Image {
    let s = scale.max(2) as f64;
    let xs = 3f64.sqrt() / 2.0;
    let width = ((w.width as f64 - 1.0) * xs * s + s).ceil() as u32;
    let height = ((w.height as f64 - 0.5) * s + s).ceil() as u32;
    let mut img = Image {
        width,
        height,
        rgb: vec![255; (width * height * 3) as usize],
    };
    let r = s * 0.45;
    for i in 0..w.width {
        for j in 0..w.height {
            let k = w.idx(i, j);
            let n = (w.node[k] & 0x7f).count_ones() + (w.hb[k] & 0x3f).count_ones();
            let geom = w.hb[k] & (SOLID | SINK);
            if n == 0 && geom == 0 {
                continue;
            }
            let c = node_colour(n, geom);
            let cx = i as f64 * xs * s + s / 2.0;
            let cy = height as f64 - (j as f64 + (i & 1) as f64 / 2.0) * s - s / 2.0;
            let (x0, x1) = (
                (cx - r).floor().max(0.0) as u32,
                ((cx + r).ceil() as u32).min(width - 1),
            );
            let (y0, y1) = (
                (cy - r).floor().max(0.0) as u32,
                ((cy + r).ceil() as u32).min(height - 1),
            );
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let (dx, dy) = (x as f64 + 0.5 - cx, y as f64 + 0.5 - cy);
                    if geom != 0 || dx * dx + dy * dy <= r * r {
                        let p = ((y * width + x) * 3) as usize;
                        img.rgb[p..p + 3].copy_from_slice(&c);
                    }
                }
            }
        }
    }
    img
}

/// Write an image as PNG.
pub fn write_png(img: &Image, path: &Path) -> Result<(), GmlgError> {
    let io = |e: std::io::Error| GmlgError::Io {
        context: format!("writing {}", path.display()),
        source: e,
    };
    let f = std::fs::File::create(path).map_err(io)?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(f), img.width, img.height);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut wr = enc.write_header().map_err(|e| GmlgError::Io {
        context: format!("writing {}", path.display()),
        source: std::io::Error::other(e),
    })?;
    wr.write_image_data(&img.rgb).map_err(|e| GmlgError::Io {
        context: format!("writing {}", path.display()),
        source: std::io::Error::other(e),
    })?;
    Ok(())
}
