//! Rebuilds the server when a migration changes (`sqlx::migrate!` embeds them) or a
//! file of the dashboard's bundle does (`serve::bundle` embeds `static/`).
fn main() {
    println!("cargo:rerun-if-changed=../migrations");
    println!("cargo:rerun-if-changed=../static");
}
