fn main() -> std::process::ExitCode {
    dimu_sim::run()
}
