//! `sccn`: the host command-line tool.
fn main() {
    eprintln!("sccn: the pipeline is not wired yet");
    std::process::exit(2);
}
