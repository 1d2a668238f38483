fn main() -> std::process::ExitCode {
    dimu_live_view::main()
}
