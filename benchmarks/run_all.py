"""Run every speed benchmark in sequence: ``make bench``."""

from benchmarks import bench_env, bench_mpc, bench_sim, bench_terrain, bench_walk, profile_env


def main() -> None:
    for name, module in (("simulator", bench_sim), ("terrain", bench_terrain), ("MPC", bench_mpc),
                         ("walking throughput", bench_walk)):
        print(f"\n## {name}\n")
        module.main([])
    print("\n## Gymnasium env\n")
    bench_env.main([])
    print("\n## Where the env's time goes\n")
    profile_env.main([])


if __name__ == "__main__":
    main()
