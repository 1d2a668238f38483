fn main() -> std::process::ExitCode {
    dimu_motor::run()
}
