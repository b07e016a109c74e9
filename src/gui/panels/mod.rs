//! The side panel's parts, each a function of the session (and nothing else of the app) that
//! draws and pushes [`Command`](super::commands::Command)s for what the user asked: none of
//! them changes the document itself, so none needs the whole `App`.

pub mod fit_summary;
pub mod guidance;
pub mod pair_table;
pub mod survey_list;
