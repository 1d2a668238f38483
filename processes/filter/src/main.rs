fn main() -> std::process::ExitCode {
    dimu_filter::run()
}
