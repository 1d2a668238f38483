fn main() -> std::process::ExitCode {
    dimu_attitude::run()
}
