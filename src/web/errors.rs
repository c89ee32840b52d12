//! How every error of the JS API reaches JS: a real `Error` with a `code` property (an
//! [`ErrorCode`] a program can switch on) and a message a person understands. The synchronous
//! and the asynchronous exports raise the same codes.

use js_sys::{Object, Reflect};
use wasm_bindgen::prelude::*;
use wasm_bindgen::JsCast;

use crate::error::ErrorCode;
use crate::js_options::unknown_key;

/// A JS `Error` with a `code` property.
pub(crate) fn coded(code: ErrorCode, message: impl std::fmt::Display) -> JsValue {
    let e = js_sys::Error::new(&message.to_string());
    let _ = Reflect::set(&e, &"code".into(), &code.as_str().into());
    e.into()
}

/// A library error, with its own code.
pub(crate) fn lib_err(e: impl Into<crate::Error>) -> JsValue {
    let e = e.into();
    coded(e.code(), &e)
}

/// A bad argument or option.
pub(crate) fn bad_option(message: impl std::fmt::Display) -> JsValue {
    coded(ErrorCode::BadOption, message)
}

/// A failure inside the bindings themselves (a value serde-wasm-bindgen could not convert).
pub(crate) fn internal(e: impl std::fmt::Display) -> JsValue {
    coded(ErrorCode::Internal, e)
}

/// serde-wasm-bindgen reads only the fields it knows, so a misspelt option would be ignored in
/// silence: refuse unknown keys by name instead (BAD_OPTION).
pub(crate) fn check_keys(value: &JsValue, what: &str, known: &[&str]) -> Result<(), JsValue> {
    let Some(obj) = value.dyn_ref::<Object>() else { return Ok(()) };
    let keys: Vec<String> = Object::keys(obj).iter().filter_map(|k| k.as_string()).collect();
    match unknown_key(what, keys.iter().map(String::as_str), known) {
        Some(message) => Err(bad_option(message)),
        None => Ok(()),
    }
}
