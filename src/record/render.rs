//! PNG pictures of the lattice: every node a disc at its true hexagonal position, shaded by
//! its particle count (as the paper's Fig. 5); solid geometry grey, sinks pale blue with the
//! rim (the edge between sink and fluid nodes) drawn as a dark line; optional velocity arrows.

use crate::engine::world::{GEOM, SINK, SOLID, World};
use crate::error::GmlgError;
use crate::ruleset::lattice::{MOVERS, momentum_of};
use std::path::Path;

/// An RGB raster.
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

/// How to draw a lattice.
#[derive(Clone, Copy, Debug)]
pub struct RenderOptions {
    /// Pixels per lattice unit (node spacing); at least 2.
    pub scale: u32,
    /// Draw each node's net velocity (the sum of its movers' velocities) as an arrow.
    pub arrows: bool,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            scale: 8,
            arrows: false,
        }
    }
}

/// Colour of solid geometry, sinks, the rim line and velocity arrows.
pub const SOLID_COLOUR: [u8; 3] = [120, 120, 120];
pub const SINK_COLOUR: [u8; 3] = [200, 225, 255];
pub const RIM_COLOUR: [u8; 3] = [20, 40, 140];
pub const ARROW_COLOUR: [u8; 3] = [200, 0, 0];
pub const BACKGROUND: [u8; 3] = [255, 255, 255];

/// Colour of a node with `n` particles (0..=7), or of geometry.
pub fn node_colour(n: u32, geom: u8) -> [u8; 3] {
    if geom & SOLID != 0 {
        return SOLID_COLOUR;
    }
    if geom & SINK != 0 {
        return SINK_COLOUR;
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
    render_state(
        w.width,
        w.height,
        &w.node,
        &w.hb,
        &RenderOptions {
            scale,
            arrows: false,
        },
    )
}

/// Size in pixels of the picture of a `width`×`height` lattice.
pub fn image_size(width: usize, height: usize, scale: u32) -> (u32, u32) {
    let (w, h) = image_size_u64(width, height, scale);
    let side = |x: u64| u32::try_from(x).unwrap_or(u32::MAX);
    (side(w), side(h))
}

/// The largest picture side the run pictures (`pile.png`, `silo.png`) are drawn at.
pub const PICTURE_MAX_SIDE: u64 = 8192;

/// The scale of a run's picture: 8 pixels per node spacing, less for a lattice whose picture
/// would be more than [`PICTURE_MAX_SIDE`] pixels on a side (at least 2).
pub fn picture_scale(width: usize, height: usize) -> u32 {
    (2..=8)
        .rev()
        .find(|&s| {
            let (w, h) = image_size_u64(width, height, s);
            w.max(h) <= PICTURE_MAX_SIDE
        })
        .unwrap_or(2)
}

fn image_size_u64(width: usize, height: usize, scale: u32) -> (u64, u64) {
    let s = scale.max(2) as f64;
    let xs = 3f64.sqrt() / 2.0;
    (
        ((width as f64 - 1.0) * xs * s + s).ceil() as u64,
        ((height as f64 - 0.5) * s + s).ceil() as u64,
    )
}

/// Memory to draw and encode a picture of a `width` × `height` lattice at `scale`: the raster
/// and the encoder's buffer of about the same size.
pub fn image_bytes(width: usize, height: usize, scale: u32) -> u64 {
    let (w, h) = image_size_u64(width, height, scale);
    w.saturating_mul(h).saturating_mul(3 * 2)
}

/// Refuse, before any work, pictures of a `width` × `height` lattice at `scale` that would
/// not fit in memory or in a PNG (sides below 2^31); `setting` = `scale` is what asked for it.
pub fn check_image(
    setting: crate::error::Setting,
    width: usize,
    height: usize,
    scale: u32,
) -> Result<(), GmlgError> {
    let (w, h) = image_size_u64(width, height, scale);
    let say = |why: String| {
        GmlgError::setting(
            setting,
            scale,
            format!("a {width}×{height} lattice's pictures would be {w}×{h} pixels: {why}"),
        )
    };
    if w.max(h) >= 1 << 31 {
        return Err(say("more than a PNG holds".into()));
    }
    crate::memory::fits(image_bytes(width, height, scale))
        .map_err(|why| say(format!("drawing one {why}")))
}

/// Pixel centre of node (i, j) in a picture `img_height` pixels high.
pub fn node_centre(i: usize, j: usize, scale: u32, img_height: u32) -> (f64, f64) {
    let s = scale.max(2) as f64;
    let xs = 3f64.sqrt() / 2.0;
    (
        i as f64 * xs * s + s / 2.0,
        img_height as f64 - (j as f64 + (i & 1) as f64 / 2.0) * s - s / 2.0,
    )
}

/// Render a state given by its parts (column-major node and half-bond bytes).
pub fn render_state(
    width: usize,
    height: usize,
    node: &[u8],
    hb: &[u8],
    opts: &RenderOptions,
) -> Image {
    let s = opts.scale.max(2) as f64;
    let xs = 3f64.sqrt() / 2.0;
    let (iw, ih) = image_size(width, height, opts.scale);
    let mut img = Image {
        width: iw,
        height: ih,
        rgb: std::iter::repeat_n(BACKGROUND, iw as usize * ih as usize)
            .flatten()
            .collect(),
    };
    let r = s * 0.45;
    let idx = |i: usize, j: usize| i * height + j;
    for i in 0..width {
        for j in 0..height {
            let k = idx(i, j);
            let n = (node[k] & 0x7f).count_ones() + (hb[k] & 0x3f).count_ones();
            let geom = hb[k] & GEOM;
            if n == 0 && geom == 0 {
                continue;
            }
            let c = node_colour(n, geom);
            let (cx, cy) = node_centre(i, j, opts.scale, ih);
            let (x0, x1) = (
                (cx - r).floor().max(0.0) as u32,
                ((cx + r).ceil() as u32).min(iw - 1),
            );
            let (y0, y1) = (
                (cy - r).floor().max(0.0) as u32,
                ((cy + r).ceil() as u32).min(ih - 1),
            );
            for y in y0..=y1 {
                for x in x0..=x1 {
                    let (dx, dy) = (x as f64 + 0.5 - cx, y as f64 + 0.5 - cy);
                    if geom != 0 || dx * dx + dy * dy <= r * r {
                        img.put(x, y, c);
                    }
                }
            }
        }
    }
    // The rim: a line on the side of a sink node that faces a fluid node in the next column.
    let lw = (s / 8.0).max(1.0);
    for i in 0..width {
        for j in 0..height {
            if hb[idx(i, j)] & SINK == 0 {
                continue;
            }
            let (cx, cy) = node_centre(i, j, opts.scale, ih);
            for (ni, side) in [(i.wrapping_sub(1), -1.0), (i + 1, 1.0)] {
                if ni >= width || hb[idx(ni, j)] & GEOM != 0 {
                    continue;
                }
                let x = cx + side * xs * s / 2.0;
                img.fill_rect(
                    x - lw / 2.0,
                    cy - s / 2.0,
                    x + lw / 2.0,
                    cy + s / 2.0,
                    RIM_COLOUR,
                );
            }
        }
    }
    if opts.arrows {
        for i in 0..width {
            for j in 0..height {
                let k = idx(i, j);
                let movers = node[k] & MOVERS;
                if movers == 0 || hb[k] & GEOM != 0 {
                    continue;
                }
                let (px, py) = momentum_of(movers);
                // Lattice velocity units: x in columns (√3/2), y in half rows.
                let (vx, vy) = (px as f64 * xs, py as f64 / 2.0);
                let len = (vx * vx + vy * vy).sqrt();
                if len == 0.0 {
                    continue;
                }
                let (cx, cy) = node_centre(i, j, opts.scale, ih);
                let l = 0.45 * s * len.min(2.0) / len;
                let (ex, ey) = (cx + vx * l, cy - vy * l);
                img.line(cx, cy, ex, ey, ARROW_COLOUR);
                // Arrow head: two short strokes back from the tip at ±30°.
                let (ux, uy) = ((cx - ex) / (l * len), (cy - ey) / (l * len));
                let h = 0.2 * s;
                for a in [0.5f64, -0.5] {
                    let (c, sn) = (a.cos(), a.sin());
                    let (hx, hy) = (ux * c - uy * sn, ux * sn + uy * c);
                    img.line(ex, ey, ex + hx * h, ey + hy * h, ARROW_COLOUR);
                }
            }
        }
    }
    img
}

impl Image {
    #[inline]
    fn put(&mut self, x: u32, y: u32, c: [u8; 3]) {
        if x < self.width && y < self.height {
            let p = (y as usize * self.width as usize + x as usize) * 3;
            self.rgb[p..p + 3].copy_from_slice(&c);
        }
    }

    /// The colour at pixel (x, y), counted from the top left.
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let p = (y as usize * self.width as usize + x as usize) * 3;
        [self.rgb[p], self.rgb[p + 1], self.rgb[p + 2]]
    }

    fn fill_rect(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, c: [u8; 3]) {
        let xa = x0.round().max(0.0) as u32;
        let ya = y0.round().max(0.0) as u32;
        let xb = (x1.round().max(0.0) as u32).min(self.width);
        let yb = (y1.round().max(0.0) as u32).min(self.height);
        for y in ya..yb {
            for x in xa..xb {
                self.put(x, y, c);
            }
        }
    }

    fn line(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, c: [u8; 3]) {
        let n = ((x1 - x0).abs().max((y1 - y0).abs()).ceil() as usize).max(1);
        for t in 0..=n {
            let f = t as f64 / n as f64;
            let (x, y) = (x0 + (x1 - x0) * f, y0 + (y1 - y0) * f);
            if x >= 0.0 && y >= 0.0 {
                self.put(x as u32, y as u32, c);
            }
        }
    }
}

/// Write an image as PNG, atomically (a temporary file renamed into place).
pub fn write_png(img: &Image, path: &Path) -> Result<(), GmlgError> {
    use image::ImageEncoder;
    let mut bytes = Vec::new();
    image::codecs::png::PngEncoder::new(&mut bytes)
        .write_image(
            &img.rgb,
            img.width,
            img.height,
            image::ExtendedColorType::Rgb8,
        )
        .map_err(|e| {
            GmlgError::io(
                format!("encoding {}", path.display()),
                std::io::Error::other(e),
            )
        })?;
    crate::io::write_atomic(path, &bytes)
}
