using System;
using System.Collections.Generic;
using System.Diagnostics;
using System.Globalization;
using System.IO;
using System.Linq;
using System.Threading;
using Bcssn.Sim.Protocol;
using Bcssn.Sim.Session;
using Bcssn.Sim.Transport;

namespace Bcssn.Sim.ReferenceClient
{
    /// <summary>
    /// The C# reference client: the package's own ZenohTransport and BcssnSession drive the reference scene against a
    /// running `bcssn-sim serve`, episode after episode, and print one JSON line (world_id, episodes, steps, collisions,
    /// lockstep round-trip latency p50/p99 in ms). `make csharp-client CONNECT=...` builds and runs it; the end-to-end
    /// tests (tests/test_unity_zenoh.py) run it with --events and --actions and read what it did.
    /// Exit status: 0 done, 2 the server refused this protocol version, 1 bad arguments or no Zenoh session.
    /// </summary>
    public static class Program
    {
        private const double DtS = 0.1;

        private const string Usage = "usage: ReferenceClient.exe --connect ENDPOINT [--episodes N] [--steps N (0: until stdin closes)]\n" +
            "  [--seed S] [--world-id ID] [--mode lockstep|streaming] [--real-time] [--step-timeout-s T]\n" +
            "  [--protocol-version X.Y.Z] [--events] [--actions FILE]";

        /// <summary>Entry point.</summary>
        public static int Main(string[] args)
        {
            Options options;
            try { options = Options.Parse(args); }
            catch (ArgumentException e)
            {
                Console.Error.WriteLine(e.Message + "\n" + Usage);
                return 1;
            }
            int status;
            try { status = Run(options); }
            catch (ZenohException e)
            {
                Console.Error.WriteLine("error: " + e.Message);
                status = 1;
            }
            // Every transport is disposed by now; without this mono would wait forever for zenoh's threads at exit.
            ZenohTransport.StopRuntime();
            return status;
        }

        private static int Run(Options options)
        {
            var hello = new WorldHello { WorldId = options.WorldId, WorldName = "unity-reference-csharp", Mode = options.Mode };
            if (options.ProtocolVersion != null) hello.ProtocolVersion = options.ProtocolVersion;
            var settings = new SessionSettings { Hello = hello, StepTimeoutS = options.StepTimeoutS };
            var events = new EventLog(options.Events);
            var latenciesMs = new List<double>();
            long steps = 0, fallbacks = 0;
            var collisions = new Dictionary<CollisionType, long>();
            var stop = new StopSignal(options.Steps == 0);
            using (var actions = options.ActionsPath == null ? null : new StreamWriter(options.ActionsPath))
            using (var transport = new ZenohTransport(options.Connect))
            using (var session = new BcssnSession(transport, settings))
            {
                session.StateChanged += (previous, next) => events.Write("state", "\"from\":" + Quote(previous.ToString()) + ",\"to\":" + Quote(next.ToString()));
                session.Connected += info => events.Write("connected", "\"server_id\":" + Quote(info.ServerId) + ",\"reconnects\":" + session.ReconnectCount);
                session.ServerError += error => events.Write("server_error", "\"code\":" + Quote(error.Code.ToString()) + ",\"text\":" + Quote(error.Text));
                session.Connect();
                for (long episode = 0; episode < options.Episodes && session.State != SessionState.VersionRefused; episode++)
                {
                    var world = new ReferenceWorld(session, new ReferenceScene(options.Seed + episode), episode, DtS);
                    session.SendMap(world.EpisodeMap());
                    while (session.State != SessionState.VersionRefused && (options.Steps == 0 ? !stop.Requested : world.Steps < options.Steps))
                    {
                        var clock = Stopwatch.StartNew();
                        StepResult result = world.Step();
                        double elapsedMs = clock.Elapsed.TotalMilliseconds;
                        if (result.IsFallback) fallbacks++;
                        else if (options.Mode == SteppingMode.Lockstep) latenciesMs.Add(elapsedMs);
                        events.Write("step", StepFields(episode, world.Steps - 1, result) + ",\"elapsed_ms\":" + Number(elapsedMs));
                        if (actions != null) actions.WriteLine("{" + StepFields(episode, world.Steps - 1, result) + "," + Trajectory(result.Action) + "}");
                        if (options.RealTime) Thread.Sleep(TimeSpan.FromSeconds(Math.Max(0.0, DtS - elapsedMs / 1000.0)));
                    }
                    if (session.State == SessionState.VersionRefused) break;
                    bool acknowledged = session.EndEpisode(world.Summary());
                    events.Write("episode_end", "\"episode\":" + episode + ",\"acknowledged\":" + (acknowledged ? "true" : "false"));
                    steps += world.Steps;
                    foreach (KeyValuePair<CollisionType, long> pair in world.Collisions)
                        collisions[pair.Key] = (collisions.ContainsKey(pair.Key) ? collisions[pair.Key] : 0) + pair.Value;
                }
                Console.WriteLine(Summary(options, session, steps, fallbacks, collisions, latenciesMs));
                return session.State == SessionState.VersionRefused ? 2 : 0;
            }
        }

        private static string StepFields(long episode, long step, StepResult result)
        {
            Controls c = result.Action.Controls;
            return "\"episode\":" + episode + ",\"step\":" + step + ",\"fallback\":" + Quote(result.Reason.ToString())
                + ",\"drive_force_n\":" + Number(c.DriveForceN) + ",\"brake_force_n\":" + Number(c.BrakeForceN)
                + ",\"steering_rad\":" + Number(c.SteeringRad);
        }

        private static string Trajectory(ActionMessage action)
        {
            return "\"trajectory_world\":[" + string.Join(",", action.TrajectoryWorld.Select(
                w => "[" + Number(w.XM) + "," + Number(w.YM) + "," + Number(w.YawRad) + "]").ToArray()) + "]";
        }

        private static string Summary(Options options, BcssnSession session, long steps, long fallbacks, Dictionary<CollisionType, long> collisions, List<double> latenciesMs)
        {
            var fields = new List<string>
            {
                "\"world_id\":" + Quote(options.WorldId),
                "\"mode\":" + Quote(options.Mode.ToString().ToLowerInvariant()),
                "\"episodes\":" + options.Episodes,
                "\"steps\":" + steps,
                "\"collisions\":" + collisions.Values.Sum(),
                "\"collisions_by_type\":{" + string.Join(",", collisions.Select(p => Quote(p.Key.ToString().ToLowerInvariant()) + ":" + p.Value).ToArray()) + "}",
                "\"fallbacks\":" + fallbacks,
                "\"timeouts\":" + session.TimeoutCount,
                "\"reconnects\":" + session.ReconnectCount,
                "\"latency_count\":" + latenciesMs.Count,
                "\"latency_p50_ms\":" + Percentile(latenciesMs, 0.50),
                "\"latency_p99_ms\":" + Percentile(latenciesMs, 0.99),
                "\"state\":" + Quote(session.State.ToString()),
            };
            if (session.Refusal != null) fields.Add("\"error\":" + Quote(session.Refusal.Message));
            return "{" + string.Join(",", fields.ToArray()) + "}";
        }

        /// <summary>Nearest-rank percentile; null without samples (streaming steps have no round trip).</summary>
        private static string Percentile(List<double> values, double q)
        {
            if (values.Count == 0) return "null";
            var sorted = values.OrderBy(v => v).ToList();
            int rank = Math.Max(1, (int)Math.Ceiling(q * sorted.Count));
            return Number(Math.Round(sorted[rank - 1], 3));
        }

        private static string Number(double value) { return PythonJson.FormatDouble(value); }

        private static string Quote(string text) { return PythonJson.QuoteString(text); }

        /// <summary>One JSON line per step and session event on stderr, when asked for (the tests follow the episode by them).</summary>
        private sealed class EventLog
        {
            private readonly bool enabled;
            public EventLog(bool enabled) { this.enabled = enabled; }

            public void Write(string kind, string fields)
            {
                if (enabled) Console.Error.WriteLine("{\"event\":" + Quote(kind) + "," + fields + "}");
            }
        }

        /// <summary>With --steps 0 the episode runs until a line arrives on stdin or stdin closes.</summary>
        private sealed class StopSignal
        {
            private volatile bool requested;

            public StopSignal(bool listen)
            {
                if (!listen) return;
                var reader = new Thread(() => { Console.In.ReadLine(); requested = true; }) { IsBackground = true };
                reader.Start();
            }

            public bool Requested { get { return requested; } }
        }

        private sealed class Options
        {
            public string Connect = "tcp/127.0.0.1:7447";
            public long Episodes = 1;
            public long Steps = 100;
            public long Seed;
            public string WorldId = "unity-csharp-ref";
            public SteppingMode Mode = SteppingMode.Lockstep;
            public bool RealTime;
            public double StepTimeoutS = 1.0;
            public string ProtocolVersion;
            public bool Events;
            public string ActionsPath;

            public static Options Parse(string[] args)
            {
                var o = new Options();
                for (int i = 0; i < args.Length; i++)
                {
                    string flag = args[i];
                    Func<string> value = () =>
                    {
                        if (i + 1 >= args.Length) throw new ArgumentException(flag + " needs a value");
                        return args[++i];
                    };
                    switch (flag)
                    {
                        case "--connect": o.Connect = value(); break;
                        case "--episodes": o.Episodes = Count(flag, value(), 1); break;
                        case "--steps": o.Steps = Count(flag, value(), 0); break;
                        case "--seed": o.Seed = Count(flag, value(), 0); break;
                        case "--world-id": o.WorldId = value(); break;
                        case "--mode": o.Mode = ParseMode(value()); break;
                        case "--real-time": o.RealTime = true; break;
                        case "--step-timeout-s": o.StepTimeoutS = Seconds(flag, value()); break;
                        case "--protocol-version": o.ProtocolVersion = value(); break;
                        case "--events": o.Events = true; break;
                        case "--actions": o.ActionsPath = value(); break;
                        default: throw new ArgumentException("unknown argument " + flag);
                    }
                }
                Keys.ValidateWorldId(o.WorldId);
                return o;
            }

            private static long Count(string flag, string text, long minimum)
            {
                long n;
                if (!long.TryParse(text, NumberStyles.Integer, CultureInfo.InvariantCulture, out n) || n < minimum)
                    throw new ArgumentException(flag + " must be an integer >= " + minimum + ", not '" + text + "'");
                return n;
            }

            private static double Seconds(string flag, string text)
            {
                double s;
                if (!double.TryParse(text, NumberStyles.Float, CultureInfo.InvariantCulture, out s) || !(s > 0))
                    throw new ArgumentException(flag + " must be a positive number of seconds, not '" + text + "'");
                return s;
            }

            private static SteppingMode ParseMode(string text)
            {
                if (text == "lockstep") return SteppingMode.Lockstep;
                if (text == "streaming") return SteppingMode.Streaming;
                throw new ArgumentException("--mode must be lockstep or streaming, not '" + text + "'");
            }
        }
    }
}
