fn main() -> std::process::ExitCode {
    dimu_acquisition::run()
}
