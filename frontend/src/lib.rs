//! The piezolab dashboard: a Leptos client-side app compiled to WASM, with plots drawn
//! by plotters on `<canvas>` elements.
//!
//! [`plot`] holds the plots as plain functions over any plotters backend (tested
//! natively on SVG); the app itself (`app`) exists only for `wasm32`.
//!
//! ```
//! use frontend::plot::{Band, POSITION_COLOR, reduce};
//! let t = [0.0, 0.5, 1.0];
//! let y = [1.0, 3.0, 2.0];
//! let band = Band { label: "y", color: POSITION_COLOR, t: &t, lo: &y, hi: &y };
//! let cols = reduce(&band, 0.0, 1.0, 1);
//! assert_eq!((cols[0].lo, cols[0].hi), (1.0, 3.0));
//! ```

pub mod plot;

#[cfg(target_arch = "wasm32")]
mod app;
