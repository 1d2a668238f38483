fn main() -> std::process::ExitCode {
    dimu_telemetry::main()
}
