//! Fitters for the tests: the configuration of one started in the test's
//! own process.

/// A fitter on loopback `port` with id `id`, logging to `log_dir`, every
/// other setting its default.
pub fn fitter_config(
    port: u16,
    log_dir: &std::path::Path,
    id: &str,
) -> afmfit::daemon::ServeConfig {
    afmfit::daemon::ServeConfig {
        fitter_id: id.into(),
        listen: vec![format!("tcp/127.0.0.1:{port}")],
        log_dir: log_dir.to_path_buf(),
        ..afmfit::daemon::ServeConfig::default()
    }
}
