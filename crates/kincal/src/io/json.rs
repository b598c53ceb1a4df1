//! Every JSON document kincal writes opens with `"schema": "kincal.<kind>/<version>"`, so that a
//! script can tell what it reads and when its layout changed. The kinds and their fields are
//! listed in `docs/formats.md`.

use serde::Serialize;

/// Layout version of every kind of JSON document; raised when a field changes meaning or goes.
pub const JSON_VERSION: u32 = 1;

/// The schema name of a kind of document: `kincal.<kind>/<version>`.
pub fn schema_name(kind: &str) -> String {
    format!("kincal.{kind}/{JSON_VERSION}")
}

/// A document of kind `kind`: `{"schema": ..., <the fields of body>}`. `body` must serialise as
/// a map (a struct); lists go inside a struct field.
#[derive(Serialize)]
pub struct Versioned<'a, T: Serialize + ?Sized> {
    pub schema: String,
    #[serde(flatten)]
    pub body: &'a T,
}

impl<'a, T: Serialize + ?Sized> Versioned<'a, T> {
    pub fn new(kind: &str, body: &'a T) -> Versioned<'a, T> {
        Versioned {
            schema: schema_name(kind),
            body,
        }
    }
}
