fn main() -> std::process::ExitCode {
    dimu_recorder::run()
}
