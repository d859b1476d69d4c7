using System;
using System.Collections.Concurrent;
using System.Collections.Generic;
using Bcssn.Sim.Protocol;
using Bcssn.Sim.Transport;

namespace Bcssn.Sim.Session
{
    /// <summary>
    /// One world's connection to a bcssn-sim server, as a state machine driven by the caller's thread
    /// (Unity: FixedUpdate). Disconnected -> Handshaking (query the world's own hello key with the WorldHello; another major
    /// version -> VersionRefused) -> Connected (the episode's map sent as a query, acknowledged) -> Stepping
    /// (lockstep: query step with each observation and wait up to the step timeout; streaming: put the observation
    /// and take the latest action). A step without an action gets the brake-to-stop fallback; after
    /// <see cref="SessionSettings.TimeoutsBeforeReconnect"/> in a row, or when the server answers that it does not
    /// know this world (it restarted), the session reconnects with exponential backoff and re-sends the map.
    /// Events are raised on the caller's thread, inside <see cref="Connect"/>, <see cref="SendMap"/> and <see cref="Step"/>.
    /// </summary>
    public sealed class BcssnSession : IDisposable
    {
        private readonly ITransport transport;
        private readonly SessionSettings settings;
        private readonly IClock clock;
        private readonly Backoff backoff;
        private readonly ConcurrentQueue<byte[]> incomingErrors = new ConcurrentQueue<byte[]>();
        private readonly object latestGate = new object();
        private readonly List<IDisposable> declarations = new List<IDisposable>();
        private byte[] receivedActionBytes;   // guarded by latestGate: written on a transport thread
        private double receivedActionAtS;     // guarded by latestGate
        private ActionMessage latestAction;   // the session's thread only, as latestActionAtS
        private double latestActionAtS;
        private MapMessage map;
        private double nextReconnectAtS;

        /// <summary>Creates the session; nothing is sent before <see cref="Connect"/>.</summary>
        public BcssnSession(ITransport transport, SessionSettings settings, IClock clock = null)
        {
            if (transport == null) throw new ArgumentNullException(nameof(transport));
            if (settings == null) throw new ArgumentNullException(nameof(settings));
            Keys.ValidateWorldId(settings.Hello.WorldId);
            this.transport = transport;
            this.settings = settings;
            this.clock = clock ?? new MonotonicClock();
            backoff = new Backoff(settings.ReconnectInitialBackoffS, settings.ReconnectMaxBackoffS);
        }

        /// <summary>Raised on every state change, with (previous, current).</summary>
        public event Action<SessionState, SessionState> StateChanged;

        /// <summary>Raised after each successful handshake (first connection and every reconnection).</summary>
        public event Action<ServerInfo> Connected;

        /// <summary>Raised for every ErrorMessage from the server (a step's refusal or one put on the world's error key).</summary>
        public event Action<ErrorMessage> ServerError;

        /// <summary>Raised when the server speaks another protocol major version.</summary>
        public event Action<VersionMismatchException> VersionRefused;

        /// <summary>Raised for every step that got the fallback action.</summary>
        public event Action<StepResult> FallbackUsed;

        /// <summary>The current state.</summary>
        public SessionState State { get; private set; }

        /// <summary>The server's answer to the last successful handshake; null before.</summary>
        public ServerInfo ServerInfo { get; private set; }

        /// <summary>The refusal that put the session in <see cref="SessionState.VersionRefused"/>; null otherwise.</summary>
        public VersionMismatchException Refusal { get; private set; }

        /// <summary>Steps that got no action in time, in total.</summary>
        public int TimeoutCount { get; private set; }

        /// <summary>Steps in a row without an action.</summary>
        public int ConsecutiveTimeouts { get; private set; }

        /// <summary>Successful handshakes after the first one.</summary>
        public int ReconnectCount { get; private set; }

        /// <summary>The world's id.</summary>
        public string WorldId { get { return settings.Hello.WorldId; } }

        /// <summary>
        /// Declares the liveliness token and the error/action subscriptions (once), then tries the handshake.
        /// True when connected; otherwise the session is Reconnecting (it retries inside <see cref="Step"/>) or VersionRefused.
        /// </summary>
        public bool Connect()
        {
            if (declarations.Count == 0)
            {
                declarations.Add(transport.DeclareLivelinessToken(Keys.Alive(WorldId)));
                declarations.Add(transport.Subscribe(Keys.Error(WorldId), (key, payload) => incomingErrors.Enqueue(payload)));
                declarations.Add(transport.Subscribe(Keys.Action(WorldId), (key, payload) => OnStreamedAction(payload)));
            }
            return Handshake();
        }

        /// <summary>
        /// Sends the episode's map (planner frame) and waits for the acknowledgement. The map is kept and re-sent after
        /// every handshake. False when it was not acknowledged (the session then reconnects with backoff) or the session
        /// is not connected (the map goes out after the next successful handshake).
        /// </summary>
        public bool SendMap(MapMessage episodeMap)
        {
            if (episodeMap == null) throw new ArgumentNullException(nameof(episodeMap));
            map = episodeMap;
            return IsConnected() && SendKeptMap();
        }

        /// <summary>
        /// The action for <paramref name="observation"/> (planner frame): the server's, or the brake-to-stop fallback
        /// when none arrived in time, the session is not connected, or the server refused the observation.
        /// </summary>
        /// <exception cref="ProtocolException">The observation itself cannot be encoded (e.g. a NaN, named by field).</exception>
        public StepResult Step(Observation observation)
        {
            if (observation == null) throw new ArgumentNullException(nameof(observation));
            byte[] payload = Codec.Encode(observation);
            DispatchIncomingErrors();
            if (State == SessionState.Reconnecting && clock.NowSeconds >= nextReconnectAtS) Handshake();
            if (!IsConnected()) return Fallback(observation, FallbackReason.NotConnected);
            return settings.Hello.Mode == SteppingMode.Lockstep ? LockstepStep(observation, payload, true) : StreamingStep(observation, payload);
        }

        /// <summary>Reports the episode's metrics (acknowledged). False when no acknowledgement came.</summary>
        public bool EndEpisode(EpisodeEnd summary)
        {
            if (summary == null) throw new ArgumentNullException(nameof(summary));
            return IsConnected() && Query(Keys.Episode(WorldId), Codec.Encode(summary), settings.StepTimeoutS) is ServerInfo;
        }

        /// <summary>Undeclares the token and subscriptions (the server sees the world leave).</summary>
        public void Dispose()
        {
            foreach (IDisposable declaration in declarations) declaration.Dispose();
            declarations.Clear();
            SetState(SessionState.Disconnected);
        }

        private StepResult LockstepStep(Observation observation, byte[] payload, bool mayRetry)
        {
            Message reply = Query(Keys.Step(WorldId), payload, settings.StepTimeoutS);
            var action = reply as ActionMessage;
            if (action != null) return Accept(action);
            if (State == SessionState.VersionRefused) return Fallback(observation, FallbackReason.NotConnected);
            if (reply == null) return Timeout(observation);
            var error = reply as ErrorMessage;
            if (error == null || !ServerLostThisWorld(error)) return Fallback(observation, FallbackReason.Refused);
            // The server restarted and forgot this world: handshake (and map) again, then retry once.
            StartReconnecting();
            if (mayRetry && Handshake()) return LockstepStep(observation, payload, false);
            return Fallback(observation, FallbackReason.NotConnected);
        }

        private StepResult StreamingStep(Observation observation, byte[] payload)
        {
            transport.Put(Keys.Observation(WorldId), payload);
            TakeStreamedAction();
            ActionMessage action = latestAction;
            bool fresh = action != null && action.EpisodeId == observation.EpisodeId
                && clock.NowSeconds - latestActionAtS <= settings.StreamingActionMaxAgeS;
            return fresh ? Accept(action) : Timeout(observation);
        }

        private StepResult Accept(ActionMessage action)
        {
            ConsecutiveTimeouts = 0;
            SetState(SessionState.Stepping);
            return new StepResult(action, FallbackReason.None);
        }

        private StepResult Timeout(Observation observation)
        {
            TimeoutCount++;
            ConsecutiveTimeouts++;
            if (ConsecutiveTimeouts >= settings.TimeoutsBeforeReconnect) StartReconnecting();
            return Fallback(observation, FallbackReason.Timeout);
        }

        private StepResult Fallback(Observation observation, FallbackReason reason)
        {
            var result = new StepResult(FallbackAction.BrakeToStop(observation, settings.Hello.Vehicle), reason);
            Raise(FallbackUsed, result);
            return result;
        }

        private bool Handshake()
        {
            SetState(SessionState.Handshaking);
            Message reply = Query(Keys.Hello(WorldId), Codec.Encode(settings.Hello), settings.HandshakeTimeoutS);
            var info = reply as ServerInfo;
            if (info == null)
            {
                if (State != SessionState.VersionRefused) ScheduleReconnect();
                return false;
            }
            bool reconnection = ServerInfo != null;
            ServerInfo = info;
            ConsecutiveTimeouts = 0;
            SetState(SessionState.Connected);
            if (map != null && !SendKeptMap()) return false;
            backoff.Reset();
            if (reconnection) ReconnectCount++;
            Raise(Connected, info);
            return true;
        }

        private bool SendKeptMap()
        {
            if (Query(Keys.Map(WorldId), Codec.Encode(map), settings.StepTimeoutS) is ServerInfo) return true;
            if (State != SessionState.VersionRefused) ScheduleReconnect();
            return false;
        }

        /// <summary>
        /// Query and decode. Null on silence. An ErrorMessage reply (or an undecodable reply, described as one) is
        /// raised as <see cref="ServerError"/>; a version refusal moves to VersionRefused and returns null.
        /// </summary>
        private Message Query(string key, byte[] payload, double timeoutS)
        {
            byte[] bytes = transport.Query(key, payload, TimeSpan.FromSeconds(timeoutS));
            if (bytes == null) return null;
            Message reply;
            try
            {
                reply = Codec.Decode(bytes, settings.MaxMessageBytes);
            }
            catch (VersionMismatchException refusal)
            {
                Refuse(refusal);
                return null;
            }
            catch (ProtocolException failure)
            {
                reply = new ErrorMessage { WorldId = WorldId, Code = failure.Code, Text = "undecodable reply on " + key + ": " + failure.Detail, Field = failure.Field };
            }
            var error = reply as ErrorMessage;
            if (error == null) return reply;
            Raise(ServerError, error);
            if (error.Code != ErrorCode.VersionMismatch) return error;
            Refuse(new VersionMismatchException("(not announced)", WireVersion.Current, "the server refused this world: " + error.Text));
            return null;
        }

        private void Refuse(VersionMismatchException refusal)
        {
            Refusal = refusal;
            SetState(SessionState.VersionRefused);
            Raise(VersionRefused, refusal);
        }

        private void StartReconnecting()
        {
            if (State == SessionState.VersionRefused) return;
            SetState(SessionState.Reconnecting);
            nextReconnectAtS = clock.NowSeconds;
        }

        private void ScheduleReconnect()
        {
            SetState(SessionState.Reconnecting);
            nextReconnectAtS = clock.NowSeconds + backoff.NextDelayS();
        }

        private bool IsConnected()
        {
            return State == SessionState.Connected || State == SessionState.Stepping;
        }

        private static bool ServerLostThisWorld(ErrorMessage error)
        {
            return error.Code == ErrorCode.UnknownWorld || error.Code == ErrorCode.NoMap;
        }

        private void OnStreamedAction(byte[] payload)
        {
            // Runs on a transport thread: keep the newest payload and its arrival time; Step decodes it.
            lock (latestGate)
            {
                receivedActionBytes = payload;
                receivedActionAtS = clock.NowSeconds;
            }
        }

        /// <summary>Decodes the newest streamed action, if one came since the last step (on the session's thread).</summary>
        private void TakeStreamedAction()
        {
            byte[] payload;
            double receivedAtS;
            lock (latestGate)
            {
                payload = receivedActionBytes;
                receivedAtS = receivedActionAtS;
                receivedActionBytes = null;
            }
            if (payload == null) return;
            ActionMessage action;
            try { action = Codec.Decode(payload, settings.MaxMessageBytes) as ActionMessage; }
            catch (ProtocolException) { return; }
            if (action == null) return;
            latestAction = action;
            latestActionAtS = receivedAtS;
        }

        private void DispatchIncomingErrors()
        {
            byte[] payload;
            while (incomingErrors.TryDequeue(out payload))
            {
                ErrorMessage error;
                try { error = Codec.Decode(payload, settings.MaxMessageBytes) as ErrorMessage; }
                catch (ProtocolException) { continue; }
                if (error != null) Raise(ServerError, error);
            }
        }

        private void SetState(SessionState next)
        {
            SessionState previous = State;
            if (previous == next) return;
            State = next;
            if (StateChanged != null) StateChanged(previous, next);
        }

        private static void Raise<T>(Action<T> handler, T value)
        {
            if (handler != null) handler(value);
        }
    }
}
