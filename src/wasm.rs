//! The JavaScript surface (wasm32 only). See docs/js-api.md.
use wasm_bindgen::prelude::*;

/// The crate version.
#[wasm_bindgen]
pub fn version() -> String {
    crate::VERSION.to_string()
}
